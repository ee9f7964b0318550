# Overlay for a ros2_control arm: joint_state_broadcaster on /joint_states, an effort
# forward_command_controller, and a std_srvs/Trigger that brings the arm back to a start pose.
# Copy it, edit the names for your driver, and use it after paper.yaml:
#   etilc launch --config config/paper.yaml --config my_arm.yaml
# Nothing else changes: the controller and the trial manager meet the arm through these keys only.
/**:
  ros__parameters:
    joint_names: [shoulder, elbow]       # picked by name from /joint_states (it may list more joints)
    state:
      topic: /joint_states               # joint_state_broadcaster
    command:
      stamped: false                     # std_msgs/Float64MultiArray in joint_names order
      topic: /effort_controller/commands # forward_command_controller with interface_name: effort
      # reliable: auto                   # the default: reliable as the commands are unstamped (SystemDefaultsQoS)
    limits:
      effort_nm: [100.0, 40.0]           # your arm's effort limits (N m): commands are clipped to them
    arm:
      driver: external                   # no simulator: the driver is already on the ROS domain
      reset: trigger                     # call arm.reset_service between iterations ...
      reset_service: /mock_arm/home      # ... e.g. the driver's home service
      # reset: homing                    # ... or let the controller drive the arm home with a PD move:
      # home_q_rad: [1.05, 0.85]
      # homing: {kp: 100.0, kd: 20.0, max_effort_nm: 20.0, tolerance_rad: 0.01, tolerance_radps: 0.02, timeout_s: 10.0}

etilc_sim:
  ros__parameters:
    mode: realtime                       # the arm runs on its own clock
