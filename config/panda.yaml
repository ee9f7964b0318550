# A 7-joint Franka Emika Panda with gravity, under the paper's law (13)-(16), offline or through the nodes.
# Kinematics, limits and inertials: etilc_sim/data/panda.urdf (franka_description's FER, see its header).
# Names, types and allowed ranges of every key: etilc_ros/params.py.

/**:
  ros__parameters:
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    trial:
      period_s: 5.0          # T, as in the paper
      dt_s: 0.001            # 1 kHz
      t_eps_s: 0.6           # t_eps
    robot:
      model: urdf
      urdf_path: package://etilc_sim/data/panda.urdf
      base_link: panda_link0
      tip_link: panda_link8  # the flange; the payload sits here
      gravity_mps2: 9.81     # along -z of panda_link0
    reference:               # q_d,i = offset_i + amplitude_i cos(rate_i t), about a pose near Franka's "ready" pose
      offset_rad: [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]
      amplitude_rad: [0.4, 0.3, 0.4, 0.3, 0.5, 0.3, 0.5]
      angular_rate_radps: [1.0, 1.5707963267948966, 1.0, 1.5707963267948966, 1.0, 1.5707963267948966, 1.0]
    # abort.max_tau_nm is left unset: 10 times the largest effort limit, 870 N m

etilc_sim:
  ros__parameters:
    plant:
      # Reflected rotor inertia of each drive, which a URDF does not hold: 0.1 kg m^2, the value of
      # MuJoCo Menagerie's franka_emika_panda model (joint armature). Without it joint 7 alone has
      # 1.8e-4 kg m^2, below anything a 1 kHz sampled loop can hold (docs/n_joint_dynamics.md).
      armature_kgm2: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
    payload:                 # the paper's filling vessel, at the flange
      mass0_kg: 0.0
      rate_kgps: 0.3         # m_p = 0.3 t: 1.5 kg at T
      radius_m: 0.05         # a disc of R = 5 cm about the flange's z axis
      com_m: [0.0, 0.0, 0.05]  # 5 cm beyond the flange
    initial_state:           # around q_d(0) = offset + amplitude, as the paper draws q_k(0) around q_d(0)
      q_base_rad: [0.4, 0.0, 0.4, -1.7, 0.5, 2.1, 1.3]
      q_spread_rad: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
      dq_base_radps: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      dq_spread_radps: [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05]
    disturbance:
      amplitude_nm: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      frequency_hz: 0.5
    integrator:
      substeps: 1
    mode: realtime
    watchdog_timeout_s: 0.02
    reset:
      q_rad: [0.4, 0.0, 0.4, -1.7, 0.5, 2.1, 1.3]
      dq_radps: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

etilc_controller:
  ros__parameters:
    law: etilc
    gains: {lambda: 5.0, gamma1: 20.0, gamma2: 2.0, gamma3: 2.0, mu: 0.9, eta_bar: 30.0}
    ptype:
      learning_gain: [0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9]
    # the classical baselines (--law pdtype | qfiltered), one value per joint; not tuned for the Panda
    feedback:
      kp: [100.0, 100.0, 100.0, 100.0, 20.0, 20.0, 20.0]
      kd: [20.0, 20.0, 20.0, 20.0, 4.0, 4.0, 4.0]
    pdtype:
      learning_p: [10.0, 10.0, 10.0, 10.0, 2.0, 2.0, 2.0]
      learning_d: [2.0, 2.0, 2.0, 2.0, 0.4, 0.4, 0.4]
    qfiltered:
      learning_p: [20.0, 20.0, 20.0, 20.0, 4.0, 4.0, 4.0]
      learning_d: [4.0, 4.0, 4.0, 4.0, 0.8, 0.8, 0.8]
    sampling:
      mode: implicit
      inertia_bound_kgm2: 0.1      # the armature: the smallest eigenvalue of M is above it

etilc_trial_manager:
  ros__parameters:
    iterations: 20
    seed: 0
    abort: {max_j_rad: 50.0}
    timeout_s: 10.0
