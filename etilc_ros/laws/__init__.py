"""The learning laws, pure numpy: no ROS, no I/O besides the memory files."""

from etilc_ros.laws.base import LearningLaw, TrialGrid, saturate
from etilc_ros.laws.error_trajectory import DesiredErrorTrajectory, desired_error_trajectory, quintic_blend
from etilc_ros.laws.errors import LawError, MemoryFormatError
from etilc_ros.laws.etilc import EtilcGains, EtilcLaw
from etilc_ros.laws.memory import IterationMemory
from etilc_ros.laws.ptype import PTypeGains, PTypeLaw
from etilc_ros.laws.rectified import RectifiedGains, RectifiedLaw
from etilc_ros.laws.reference import CosineReference
from etilc_ros.laws.robust import RobustGains, RobustLaw
from etilc_ros.laws.sampling import SamplingConfig

LAW_NAMES = ("etilc", "ptype", "rectified", "robust")

__all__ = [
    "LAW_NAMES",
    "CosineReference",
    "DesiredErrorTrajectory",
    "EtilcGains",
    "EtilcLaw",
    "IterationMemory",
    "LawError",
    "LearningLaw",
    "MemoryFormatError",
    "PTypeGains",
    "PTypeLaw",
    "RectifiedGains",
    "RectifiedLaw",
    "RobustGains",
    "RobustLaw",
    "SamplingConfig",
    "TrialGrid",
    "desired_error_trajectory",
    "quintic_blend",
    "saturate",
]
