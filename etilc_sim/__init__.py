"""etilc_sim: the physics of torque-controlled arms with time-varying payload; no ROS import."""

from etilc_sim.chain import ChainData, ChainKinematics, SerialChain
from etilc_sim.errors import ModelError
from etilc_sim.integrate import IntegratorConfig, step_zoh
from etilc_sim.model import RegressorModel, RobotModel, inverse_dynamics
from etilc_sim.payload import PayloadProfile
from etilc_sim.serial_arm import ChainPayload, ChainRegressorModel, SerialChainArm
from etilc_sim.two_link import TwoLinkArm, TwoLinkGeometry
from etilc_sim.urdf import UrdfError, chain_from_urdf_file, chain_from_urdf_text

__all__ = [
    "ChainData",
    "ChainKinematics",
    "ChainPayload",
    "ChainRegressorModel",
    "IntegratorConfig",
    "ModelError",
    "PayloadProfile",
    "RegressorModel",
    "RobotModel",
    "SerialChain",
    "SerialChainArm",
    "TwoLinkArm",
    "TwoLinkGeometry",
    "UrdfError",
    "chain_from_urdf_file",
    "chain_from_urdf_text",
    "inverse_dynamics",
    "step_zoh",
]
