"""Topic, service and node names of the etilc stack, and the standard type each one carries.

Only standard interfaces are used, so `ros2 topic echo`, `ros2 bag` and `rosbags` read every
message without custom type support.
"""

from __future__ import annotations

from dataclasses import dataclass

# Nodes
SIM_NODE = "etilc_sim"
CONTROLLER_NODE = "etilc_controller"
TRIAL_MANAGER_NODE = "etilc_trial_manager"
RECORDER_NODE = "etilc_recorder"

# Topics
JOINT_STATES = "/joint_states"  # sensor_msgs/msg/JointState: name, position, velocity, effort applied
EFFORT_COMMAND = "/etilc/effort_command"  # sensor_msgs/msg/JointState: name, effort; stamp of the state
FORWARD_COMMAND = "/effort_controller/commands"  # std_msgs/msg/Float64MultiArray (ros2_control)
CLOCK = "/clock"  # rosgraph_msgs/msg/Clock (lockstep only)
CONTROLLER_RESULT = "/etilc_controller/iteration_result"  # diagnostic_msgs/msg/DiagnosticStatus
SIM_LOOP_STATS = "/etilc_sim/loop_stats"  # diagnostic_msgs/msg/DiagnosticStatus
SIM_RESET_STATE = "/etilc_sim/reset_state"  # sensor_msgs/msg/JointState: the state of the last reset
ITERATION_REPORT = "/etilc/iteration_report"  # diagnostic_msgs/msg/DiagnosticStatus
TRIAL_STATUS = "/etilc/trial_status"  # diagnostic_msgs/msg/DiagnosticStatus
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/msg/DiagnosticArray: rejection counters per node
REFERENCE = "/etilc/reference"  # trajectory_msgs/msg/JointTrajectory: the motion in use (transient local)

# Services (std_srvs/srv/Trigger)
SIM_RESET = "/etilc_sim/reset"
CONTROLLER_START = "/etilc_controller/start_iteration"
CONTROLLER_ABORT = "/etilc_controller/abort_iteration"
TRIAL_START = "/etilc/start_trial"
TRIAL_ABORT = "/etilc/abort_trial"
RECORDER_READY = "/etilc_recorder/ready"  # success once every recorded publisher is matched

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
FLOAT64_ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
STATUS_TYPE = "diagnostic_msgs/msg/DiagnosticStatus"
DIAGNOSTIC_ARRAY_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
TRIGGER_TYPE = "std_srvs/srv/Trigger"
JOINT_TRAJECTORY_TYPE = "trajectory_msgs/msg/JointTrajectory"


@dataclass(frozen=True)
class Endpoint:
    name: str
    type_name: str


TOPICS: tuple[Endpoint, ...] = (
    Endpoint(JOINT_STATES, JOINT_STATE_TYPE),
    Endpoint(EFFORT_COMMAND, JOINT_STATE_TYPE),
    Endpoint(CONTROLLER_RESULT, STATUS_TYPE),
    Endpoint(SIM_LOOP_STATS, STATUS_TYPE),
    Endpoint(SIM_RESET_STATE, JOINT_STATE_TYPE),
    Endpoint(ITERATION_REPORT, STATUS_TYPE),
    Endpoint(TRIAL_STATUS, STATUS_TYPE),
    Endpoint(DIAGNOSTICS, DIAGNOSTIC_ARRAY_TYPE),
    Endpoint(REFERENCE, JOINT_TRAJECTORY_TYPE),
)
LOCKSTEP_TOPICS: tuple[Endpoint, ...] = (Endpoint(CLOCK, CLOCK_TYPE),)
SERVICES: tuple[Endpoint, ...] = tuple(
    Endpoint(name, TRIGGER_TYPE)
    for name in (SIM_RESET, CONTROLLER_START, CONTROLLER_ABORT, TRIAL_START, TRIAL_ABORT)
)
