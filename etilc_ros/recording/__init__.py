"""Recording the etilc topics into rosbag2 bags that survive a crash (see docs/recording.md).

`SplitBagWriter` writes a bag as one closed part per iteration, `BagRecorder` feeds it from a
writer thread and applies the split rule (both without ROS); the ROS node is
`etilc_ros.nodes.recorder`, its topic and QoS table `etilc_ros.recording.topics` (rclpy).
"""

from etilc_ros.recording.bag import RecorderError, SplitBagWriter, jazzy_typestore
from etilc_ros.recording.core import DEFAULT_TOPICS, LOOP_TOPICS, BagRecorder, PartStats, RecorderStats

__all__ = [
    "DEFAULT_TOPICS",
    "LOOP_TOPICS",
    "BagRecorder",
    "PartStats",
    "RecorderError",
    "RecorderStats",
    "SplitBagWriter",
    "jazzy_typestore",
]
