# The Panda's pick and place (config/panda_pick.yaml): home (Franka's "ready" pose) -> pick (stop) -> lift
# -> place (stop) -> home in 4 s. In the form `ros2 topic echo --once <topic>` prints a
# trajectory_msgs/msg/JointTrajectory (a planner's output saved with stock tools looks like this): the
# stops give velocities and accelerations 0, the lift via point gives none (`[]`) and the spline chooses
# them (etilc_ros.motion).
header:
  stamp:
    sec: 0
    nanosec: 0
  frame_id: ''
joint_names:
- panda_joint1
- panda_joint2
- panda_joint3
- panda_joint4
- panda_joint5
- panda_joint6
- panda_joint7
points:
- positions:
  - 0.0
  - -0.785
  - 0.0
  - -2.356
  - 0.0
  - 1.571
  - 0.785
  velocities:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  accelerations:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  effort: []
  time_from_start:
    sec: 0
    nanosec: 0
- positions:
  - 0.3
  - -0.164
  - 0.06
  - -2.1424
  - -0.06
  - 1.9784
  - 1.124
  velocities:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  accelerations:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  effort: []
  time_from_start:
    sec: 1
    nanosec: 200000000
- positions:
  - 0.06
  - -0.464
  - 0.0
  - -2.2924
  - 0.0
  - 1.8284
  - 0.794
  velocities: []
  accelerations: []
  effort: []
  time_from_start:
    sec: 1
    nanosec: 800000000
- positions:
  - -0.3
  - -0.194
  - -0.06
  - -2.1724
  - 0.06
  - 1.9784
  - 0.464
  velocities:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  accelerations:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  effort: []
  time_from_start:
    sec: 2
    nanosec: 700000000
- positions:
  - 0.0
  - -0.785
  - 0.0
  - -2.356
  - 0.0
  - 1.571
  - 0.785
  velocities:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  accelerations:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  effort: []
  time_from_start:
    sec: 4
    nanosec: 0
---
