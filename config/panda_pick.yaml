# The Panda learning a pick and place of your own instead of config/panda.yaml's cosines:
#   etilc offline --config config/panda.yaml --config config/panda_pick.yaml
# An overlay: every other key is config/panda.yaml's. The motion: config/motions/panda_pick.yaml
# (README, "Your own motion").

/**:
  ros__parameters:
    trial:
      period_s: 4.0          # T: the motion's last time (etilc_ros.motion.check_period)
    reference:
      file: motions/panda_pick.yaml   # relative to this file

etilc_sim:
  ros__parameters:
    initial_state:           # around the motion's first point, home, as config/panda.yaml draws around its q_d(0)
      q_base_rad: [-0.05, -0.835, -0.05, -2.406, -0.05, 1.521, 0.735]
      q_spread_rad: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
    reset:
      q_rad: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]

etilc_controller:
  ros__parameters:
    # gamma3 of the difference law (15): with config/panda.yaml's 2.0 the torque of joints 3 and 5 over the
    # first samples of each iteration grows from about k = 12 on this motion (12.6 N m at k = 19, past joint 5's
    # 12 N m: the iteration clips and the trial ends); 0.5 holds it near 1.8 N m and J_19 below J_0 / 5.
    gains: {gamma3: 0.5}
