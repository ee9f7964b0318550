# The experiment of section VI, as one ROS 2 parameter file.
# The offline run (`etilc offline`) and the nodes (`etilc launch`) read this same file:
# every node takes `/**` and its own section; the controller never sees `etilc_sim`.
# Names, types and allowed ranges: etilc_ros/params.py (`ros2 param describe` shows them).

/**:
  ros__parameters:
    joint_names: [joint1, joint2]
    trial:
      period_s: 5.0          # T
      dt_s: 0.001            # 1 kHz
      t_eps_s: 0.6           # t_eps
    robot:
      link_lengths_m: [1.0, 0.6]   # l1, l2
      gravity_mps2: 0.0            # eq. (48) has no gravity
    reference:                     # q_d = [0.8 cos t, 0.5 cos(pi t / 2)]
      amplitude_rad: [0.8, 0.5]
      angular_rate_radps: [1.0, 1.5707963267948966]
    abort:
      max_tau_nm: 10000.0    # the controller stops (zero effort) past this; the trial aborts

etilc_sim:
  ros__parameters:
    plant: {p1: 3.4, p2: 0.2, p3: 0.15}
    payload:
      mass0_kg: 0.0
      rate_kgps: 0.3         # k1: m_p = 0.3 t
      radius_m: 0.1          # I_p = 0.01 m_p / 2
    initial_state:           # q(0) = [1 + 0.1 r1, 0.8 + 0.1 r2], dq(0) = [0.05 r3, 0.05 r4]
      q_base_rad: [1.0, 0.8]
      q_spread_rad: [0.1, 0.1]
      dq_base_radps: [0.0, 0.0]
      dq_spread_radps: [0.05, 0.05]
    disturbance:             # d_k of Remark 5; off in the paper's main experiment
      amplitude_nm: [0.0, 0.0]
      frequency_hz: 0.5
    integrator:
      substeps: 1
    mode: realtime
    watchdog_timeout_s: 0.02

etilc_controller:
  ros__parameters:
    law: etilc
    gains: {lambda: 5.0, gamma1: 5.0, gamma2: 2.0, gamma3: 2.0, mu: 0.9, eta_bar: 30.0}
    ptype:
      learning_gain: [0.9, 0.9]     # Gamma = 0.9 I
    rectified: {gamma4: 5.0, gamma5: 2.0, theta_bar: 30.0, reference_velocity: literal}
    robust: {gamma4: 2.0, nu: 0.05, d_bar: 5.0}
    sampling:
      mode: implicit                # docs/deviations.md
      inertia_bound_kgm2: 0.1

etilc_trial_manager:
  ros__parameters:
    iterations: 20
    seed: 0
    abort: {max_j_rad: 50.0}
    timeout_s: 10.0

etilc_launcher:
  ros__parameters:
    domain_id: 42
    discovery: localhost     # localhost | subnet | static (with static_peers): README, "Two hosts"
    floor:                   # before a realtime trial: the bare round trip at 1/dt (etilc_ros/floor.py) ...
      duration_s: 3.0
      max_late_fraction: 0.02  # ... holds the rate with at most 2 % of its ticks late ...
      max_stall_fraction: 0.5  # ... and no run of late ticks as long as 0.5 x trial.max_bad_samples (10)
