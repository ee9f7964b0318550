# The paper's arm learning a pick-and-place of your own instead of q_d = [0.8 cos t, 0.5 cos(pi t / 2)]:
#   etilc offline --config config/paper.yaml --config config/two_link_pick.yaml
# An overlay: every other key is config/paper.yaml's. The motion: config/motions/two_link_pick.csv
# (README, "Your own motion").

/**:
  ros__parameters:
    trial:
      period_s: 4.0          # T: the motion's last time (etilc_ros.motion.check_period)
    reference:
      file: motions/two_link_pick.csv   # relative to this file
