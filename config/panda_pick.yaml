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
