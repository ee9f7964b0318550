"""The learning laws, pure numpy: no ROS, no I/O besides the memory files."""

from etilc_ros.laws.base import LearningLaw, TrialGrid, saturate
from etilc_ros.laws.error_trajectory import DesiredErrorTrajectory, desired_error_trajectory, quintic_basis, quintic_blend
from etilc_ros.laws.errors import LawError, MemoryFormatError
from etilc_ros.laws.etilc import EtilcGains, EtilcLaw
from etilc_ros.laws.feedback import PDGains
from etilc_ros.laws.iteration_domain import IterationDomainLaw
from etilc_ros.laws.memory import IterationMemory
from etilc_ros.laws.pdtype import PDTypeGains, PDTypeLaw
from etilc_ros.laws.ptype import PTypeGains, PTypeLaw
from etilc_ros.laws.qfiltered import QFilteredGains, QFilteredLaw
from etilc_ros.laws.rectified import RectifiedGains, RectifiedLaw
from etilc_ros.laws.reference import CosineReference, Reference, SplineReference
from etilc_ros.laws.robust import RobustGains, RobustLaw
from etilc_ros.laws.sampling import SamplingConfig
from etilc_ros.laws.time_domain import TimeDomainLaw
from etilc_ros.params import LAW_NAMES  # the paper's laws, its Remark 3 variants of (14), two ILC baselines

__all__ = [
    "LAW_NAMES",
    "CosineReference",
    "DesiredErrorTrajectory",
    "EtilcGains",
    "EtilcLaw",
    "IterationDomainLaw",
    "IterationMemory",
    "LawError",
    "LearningLaw",
    "MemoryFormatError",
    "PDGains",
    "PDTypeGains",
    "PDTypeLaw",
    "PTypeGains",
    "PTypeLaw",
    "QFilteredGains",
    "QFilteredLaw",
    "RectifiedGains",
    "RectifiedLaw",
    "Reference",
    "RobustGains",
    "RobustLaw",
    "SamplingConfig",
    "SplineReference",
    "TimeDomainLaw",
    "TrialGrid",
    "desired_error_trajectory",
    "quintic_basis",
    "quintic_blend",
    "saturate",
]
