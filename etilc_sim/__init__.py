"""etilc_sim: the physics of torque-controlled arms with time-varying payload; no ROS import."""

from etilc_sim.errors import ModelError
from etilc_sim.integrate import IntegratorConfig, step_zoh
from etilc_sim.model import RegressorModel, RobotModel, inverse_dynamics
from etilc_sim.payload import PayloadProfile
from etilc_sim.two_link import TwoLinkArm, TwoLinkGeometry

__all__ = [
    "IntegratorConfig",
    "ModelError",
    "PayloadProfile",
    "RegressorModel",
    "RobotModel",
    "TwoLinkArm",
    "TwoLinkGeometry",
    "inverse_dynamics",
    "step_zoh",
]
