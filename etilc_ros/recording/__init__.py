"""Recording the etilc topics into rosbag2 bags that survive a crash (see docs/recording.md).

`SplitBagWriter` (no ROS) writes a bag as one closed part per iteration; `BagRecorder` feeds it
from a writer thread and applies the split rule; the ROS node is `etilc_ros.nodes.recorder`.
"""

from etilc_ros.recording.bag import RecorderError, SplitBagWriter, jazzy_typestore
from etilc_ros.recording.core import BagRecorder, RecorderStats
from etilc_ros.recording.topics import DEFAULT_TOPICS, LOOP_TOPICS, TopicSpec, parse_topic, parse_topics

__all__ = [
    "DEFAULT_TOPICS",
    "LOOP_TOPICS",
    "BagRecorder",
    "RecorderError",
    "RecorderStats",
    "SplitBagWriter",
    "TopicSpec",
    "jazzy_typestore",
    "parse_topic",
    "parse_topics",
]
