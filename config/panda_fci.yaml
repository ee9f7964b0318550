# Overlay for a Panda behind a ros2_control driver (the stand-in of tests/ros/mock_arm.py --plant panda,
# or a real one): joint_state_broadcaster on /joint_states (9 joints, the fingers among them), an effort
# forward_command_controller, and a std_srvs/Trigger that brings the arm near its home pose, which is
# q_d(0) of config/panda.yaml's reference. Use it after config/panda.yaml:
#   etilc launch --config config/panda.yaml --config config/panda_fci.yaml
# A driver that adds the arm's own gravity torque to every command (Franka's FCI does) also needs
#   arm: {gravity_compensated: true}
# and one that does not gets arm.idle: hold by default (README, "Arms with gravity").
/**:
  ros__parameters:
    state:
      topic: /joint_states                 # joint_state_broadcaster; joints picked by name
    command:
      stamped: false                       # std_msgs/Float64MultiArray in joint_names order
      topic: /effort_controller/commands   # forward_command_controller with interface_name: effort
    arm:
      driver: external
      reset: trigger
      reset_service: /mock_arm/home
      gravity_compensated: false           # true for a driver that compensates the arm's weight

etilc_sim:
  ros__parameters:
    mode: realtime                         # the arm runs on its own clock
