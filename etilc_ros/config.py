"""Typed, frozen configuration built from the parameter tables, and the objects it describes.

`load_config(paths)` reads one or more ROS 2 parameter files (later ones override earlier ones),
validates every key against `etilc_ros.params`, and returns an `ExperimentConfig`. The nodes
build the same `ExperimentConfig` sections from their declared parameters. The dataclasses'
defaults are the tables' (`table_default`).
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from etilc_ros.laws import (
    CosineReference,
    LAW_NAMES,
    EtilcGains,
    LawError,
    EtilcLaw,
    IterationDomainLaw,
    LearningLaw,
    PDGains,
    PDTypeGains,
    PDTypeLaw,
    PTypeGains,
    PTypeLaw,
    QFilteredGains,
    QFilteredLaw,
    RectifiedGains,
    RectifiedLaw,
    RobustGains,
    RobustLaw,
    SamplingConfig,
    SplineReference,
    TimeDomainLaw,
    TrialGrid,
)
from etilc_ros.laws.rectified import PRINTED_GRAVITY_MPS2
from etilc_ros.motion import check_motion, check_period, read_motion, resolve_motion_path
from etilc_ros.ros_yaml import load_ros_yaml, rcl_scalar  # re-exported: the parameter files are read with it
from etilc_ros.params import (
    CONTROLLER,
    LAUNCHER,
    SHARED,
    SIM,
    TABLES,
    TRIAL,
    MAX_TAU_PER_LIMIT,
    PAPER_EFFORT_LIMITS_NM,
    ConfigError,
    ParamValue,
    flatten,
    table_default,
    validate_section,
)
from etilc_sim import IntegratorConfig, PayloadProfile, TwoLinkArm, TwoLinkGeometry
from etilc_sim.chain import JointLimits, SerialChain
from etilc_sim.errors import ModelError
from etilc_sim.pinocchio_backend import NominalGravity
from etilc_sim.serial_arm import ChainPayload, ChainRegressorModel, SerialChainArm, gravity_vector
from etilc_sim.simulation import InitialStateDistribution, SinusoidalDisturbance
from etilc_sim.urdf import chain_from_urdf_file, chain_from_urdf_text, resolve_urdf_path


@dataclass(frozen=True)
class UrdfSource:
    """`robot.model: urdf`: where the chain comes from (a file, or robot_description text) and its ends."""

    path: str
    description: str
    base_link: str
    tip_link: str

    def load(self, joint_names: Sequence[str]) -> SerialChain:
        """The chain, its moving joints checked against `joint_names`; a bad URDF is a `ConfigError`."""
        try:
            if self.description:
                return chain_from_urdf_text(self.description, self.base_link, self.tip_link, joint_names)
            return chain_from_urdf_file(resolve_urdf_path(self.path), self.base_link, self.tip_link, joint_names)
        except ModelError as err:
            raise ConfigError(f"{SHARED}: {err}") from err


@dataclass(frozen=True)
class HomingConfig:
    """arm.reset: homing: a joint-space PD move to `home_q_rad`, effort clipped per joint."""

    home_q_rad: tuple[float, ...]
    kp: float = table_default("arm.homing.kp")
    kd: float = table_default("arm.homing.kd")
    max_effort_nm: float = table_default("arm.homing.max_effort_nm")
    tolerance_rad: float = table_default("arm.homing.tolerance_rad")
    tolerance_radps: float = table_default("arm.homing.tolerance_radps")
    timeout_s: float = table_default("arm.homing.timeout_s")


def command_reliable(reliable: str, stamped: bool) -> bool:
    """`command.reliable`: true, false, or auto: reliable exactly when the commands are unstamped
    (std_msgs/Float64MultiArray, which forward_command_controller subscribes to reliable)."""
    return (not stamped) if reliable == "auto" else reliable == "true"


@dataclass(frozen=True)
class ArmConfig:
    """What the stack needs from the arm, and how it gets it (docs/architecture.md, "The arm contract")."""

    driver: str = table_default("arm.driver")  # sim | external
    reset: str = table_default("arm.reset")  # sim | trigger | homing
    reset_service: str = table_default("arm.reset_service")
    homing: HomingConfig | None = None
    state_topic: str = table_default("state.topic")
    max_stamp_skew_s: float = table_default("state.max_stamp_skew_s")
    max_age_samples: int = table_default("state.max_age_samples")
    command_topic: str = table_default("command.topic")
    command_stamped: bool = table_default("command.stamped")
    command_reliable: bool = command_reliable(table_default("command.reliable"), table_default("command.stamped"))
    gravity_compensated: bool = table_default("arm.gravity_compensated")
    idle: str = "zero"  # arm.idle as resolved (`idle_mode`): zero | hold
    hold_kd: float = table_default("arm.hold.kd")


def idle_mode(idle: str, driver: str, gravity_mps2: float, gravity_compensated: bool) -> str:
    """`arm.idle` as resolved: auto is hold on an external arm with gravity whose driver does not
    compensate it (zero effort lets it fall), else zero (the simulator holds its own arm between
    iterations; a compensating driver holds the arm's weight itself)."""
    if idle != "auto":
        return idle
    return "hold" if driver == "external" and gravity_mps2 > 0.0 and not gravity_compensated else "zero"


def theta0_mode(theta0: str, robot_model: str) -> str:
    """`theta0` as resolved: auto is model for a URDF arm, zero for the paper's two-link arm."""
    if theta0 != "auto":
        return theta0
    return "model" if robot_model == "urdf" else "zero"


@dataclass(frozen=True)
class EffortLimits:
    """`limits.*`: |tau_i| <= effort_nm[i], and |tau_i - tau_i,prev| <= rate_nm_per_s dt; before a
    trial of a file motion, its inverse-dynamics torque within `margin` x effort_nm (etilc_ros.motion)."""

    effort_nm: tuple[float, ...]
    rate_nm_per_s: float = table_default("limits.effort_rate_nm_per_s")
    margin: float = table_default("limits.effort_margin")


@dataclass(frozen=True)
class SharedConfig:
    joint_names: tuple[str, ...]
    grid: TrialGrid
    t_eps_s: float
    geometry: TwoLinkGeometry
    reference: CosineReference | SplineReference  # SplineReference: reference.file (etilc_ros.motion)
    max_tau_nm: float = table_default("abort.max_tau_nm")
    arm: ArmConfig = field(default_factory=ArmConfig)
    limits: EffortLimits = field(default_factory=lambda: EffortLimits(PAPER_EFFORT_LIMITS_NM))
    max_bad_samples: int = table_default("trial.max_bad_samples")
    max_retries: int = table_default("trial.max_retries")
    robot_model: str = table_default("robot.model")
    urdf: UrdfSource | None = None  # robot_model urdf: the plant's source; the controller uses `geometry` only
    joint_limits: tuple[JointLimits, ...] = ()  # robot_model urdf: from the URDF
    position_limits_rad: tuple[tuple[float, float], ...] = ()  # limits.position_rad as (lower, upper) per joint
    chain: SerialChain | None = None  # robot_model urdf: the URDF's chain, its nominal inertials (theta0, G(q))
    gravity_mps2: float = table_default("robot.gravity_mps2")

    @property
    def abort_tau_nm(self) -> float:
        """`abort.max_tau_nm` as resolved: its value, or (0, unset) MAX_TAU_PER_LIMIT times the largest effort limit."""
        return self.max_tau_nm if self.max_tau_nm > 0.0 else MAX_TAU_PER_LIMIT * max(self.limits.effort_nm)

    def nominal_gravity(self) -> NominalGravity | None:
        """A new `NominalGravity` of the URDF's links (one per user), or None: the two-link arm, or no gravity."""
        if self.chain is None or self.gravity_mps2 <= 0.0:
            return None
        return NominalGravity(self.chain.kinematics, self.chain.link_parameters(), gravity_vector(self.gravity_mps2))


@dataclass(frozen=True)
class SimConfig:
    arm: TwoLinkArm | SerialChainArm
    integrator: IntegratorConfig
    initial_state: InitialStateDistribution
    disturbance: SinusoidalDisturbance
    mode: str
    watchdog_timeout_s: float


@dataclass(frozen=True)
class ControllerConfig:
    law: str
    gains: EtilcGains
    ptype: PTypeGains
    rectified: RectifiedGains
    robust: RobustGains
    pdtype: PDTypeGains
    qfiltered: QFilteredGains
    checkpoint_dir: str
    theta0: str = "zero"  # theta0 as resolved (`theta0_mode`): zero | model
    replay: bool = False  # run the memory of checkpoint_dir with learning off


@dataclass(frozen=True)
class TrialConfig:
    iterations: int
    seed: int
    max_j_rad: float
    timeout_s: float
    first_iteration: int = table_default("first_iteration")


@dataclass(frozen=True)
class FloorCriterion:
    """When the machine's measured bare round trip "holds the rate" (etilc_ros.floor.judge):
    etilc_launcher.floor.max_*."""

    max_late_fraction: float = table_default("floor.max_late_fraction")  # late ticks / ticks, at most
    # the longest run of late ticks, shorter than this x trial.max_bad_samples
    max_stall_fraction: float = table_default("floor.max_stall_fraction")


@dataclass(frozen=True)
class LauncherConfig:
    domain_id: int
    discovery: str = table_default("discovery")
    static_peers: tuple[str, ...] = table_default("static_peers")
    startup_timeout_s: float = table_default("startup_timeout_s")
    # the machine's bare round trip before a realtime trial (etilc_ros/floor.py)
    floor_duration_s: float = table_default("floor.duration_s")
    floor: FloorCriterion = field(default_factory=FloorCriterion)  # when that round trip "holds the rate"


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one run needs; `raw` keeps the validated flat values per section."""

    shared: SharedConfig
    sim: SimConfig
    controller: ControllerConfig
    trial: TrialConfig
    launcher: LauncherConfig
    raw: dict[str, dict[str, ParamValue]] = field(default_factory=dict)
    sources: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, object]:
        return {"sources": list(self.sources), **{k: dict(v) for k, v in self.raw.items()}}


# -- building sections from flat, validated values -----------------------------------------
def _n(values: dict[str, ParamValue], key: str, n: int, section: str) -> tuple[float, ...]:
    v = values[key]
    assert isinstance(v, list)
    if len(v) != n:
        raise ConfigError(f"{section}: {key} must have {n} elements (one per joint), got {len(v)}")
    return tuple(float(x) for x in v)


def build_shared(values: dict[str, ParamValue]) -> SharedConfig:
    names = tuple(str(x) for x in values["joint_names"])  # type: ignore[union-attr]
    n = len(names)
    robot_model = str(values["robot.model"])
    if robot_model == "two_link" and n != 2:
        raise ConfigError(f"{SHARED}: joint_names must name 2 joints for the two-link arm, got {n}")
    if len(set(names)) != n:
        raise ConfigError(f"{SHARED}: joint_names must be unique, got {list(names)}")
    period = float(values["trial.period_s"])  # type: ignore[arg-type]
    t_eps = float(values["trial.t_eps_s"])  # type: ignore[arg-type]
    if not 0.0 < t_eps < period:
        raise ConfigError(f"{SHARED}: trial.t_eps_s must be in (0, trial.period_s={period:g}), got {t_eps:g}")
    try:
        grid = TrialGrid(period_s=period, dt_s=float(values["trial.dt_s"]))  # type: ignore[arg-type]
    except ValueError as err:
        raise ConfigError(f"{SHARED}: {err}") from err
    gravity = float(values["robot.gravity_mps2"])  # type: ignore[arg-type]
    geometry: TwoLinkGeometry | ChainRegressorModel
    urdf, limits, chain = None, (), None
    if robot_model == "two_link":
        lengths = _n(values, "robot.link_lengths_m", n, SHARED)
        geometry = TwoLinkGeometry(l1_m=lengths[0], l2_m=lengths[1], gravity_mps2=gravity)
    else:
        urdf = _urdf_source(values)
        chain = urdf.load(names)
        geometry = ChainRegressorModel(chain.kinematics, gravity_vector(gravity))  # kinematics only
        limits = chain.limits
    reference: CosineReference | SplineReference
    motion_file = str(values["reference.file"])
    if motion_file:  # the cosine keys are not used
        reference = read_motion(motion_file, names)
        check_period(reference, period)
    else:
        offset = _n(values, "reference.offset_rad", n, SHARED)
        reference = CosineReference(
            amplitude_rad=_n(values, "reference.amplitude_rad", n, SHARED),
            angular_rate_radps=_n(values, "reference.angular_rate_radps", n, SHARED),
            offset_rad=offset if any(offset) else (),
        )
        _check_reference_within_limits(reference, names, limits)
    return SharedConfig(
        joint_names=names, grid=grid, t_eps_s=t_eps, geometry=geometry, reference=reference,
        max_tau_nm=float(values["abort.max_tau_nm"]),  # type: ignore[arg-type]
        arm=build_arm(values, n, robot_model, gravity),
        limits=EffortLimits(_effort_limits(values, n, limits), float(values["limits.effort_rate_nm_per_s"]),  # type: ignore[arg-type]
                            float(values["limits.effort_margin"])),  # type: ignore[arg-type]
        max_bad_samples=int(values["trial.max_bad_samples"]),  # type: ignore[arg-type]
        max_retries=int(values["trial.max_retries"]),  # type: ignore[arg-type]
        robot_model=robot_model, urdf=urdf, joint_limits=limits, position_limits_rad=_position_limits(values, names),
        chain=chain, gravity_mps2=gravity,
    )


def _position_limits(values: dict[str, ParamValue], names: Sequence[str]) -> tuple[tuple[float, float], ...]:
    """`limits.position_rad` as (lower, upper) per joint; () when it is not set."""
    flat = values["limits.position_rad"]
    assert isinstance(flat, list)
    if not flat:
        return ()
    if len(flat) != 2 * len(names):
        raise ConfigError(f"{SHARED}: limits.position_rad must have {2 * len(names)} elements (lower, upper for each "
                          f"joint), got {len(flat)}")
    pairs = tuple((float(flat[2 * i]), float(flat[2 * i + 1])) for i in range(len(names)))
    for name, (low, high) in zip(names, pairs):
        if not low < high:
            raise ConfigError(f"{SHARED}: limits.position_rad of joint {name} must be lower < upper, got [{low:g}, {high:g}]")
    return pairs


def _effort_limits(values: dict[str, ParamValue], n: int, joint_limits: Sequence[JointLimits]) -> tuple[float, ...]:
    """`limits.effort_nm`, or when it is not set: the URDF's effort limits, else the paper arm's."""
    if values["limits.effort_nm"]:
        return _n(values, "limits.effort_nm", n, SHARED)
    if joint_limits:
        return tuple(limit.effort_nm for limit in joint_limits)
    if n == len(PAPER_EFFORT_LIMITS_NM):
        return PAPER_EFFORT_LIMITS_NM
    raise ConfigError(f"{SHARED}: limits.effort_nm must give {n} effort limits (N m), one per joint")


def build_arm(values: dict[str, ParamValue], n: int, robot_model: str = "two_link", gravity: float = 0.0) -> ArmConfig:
    """The arm contract's settings, checked against each other (each message names the key)."""
    driver, reset, service = str(values["arm.driver"]), str(values["arm.reset"]), str(values["arm.reset_service"])
    stamped = bool(values["command.stamped"])
    compensated, idle = bool(values["arm.gravity_compensated"]), str(values["arm.idle"])
    if compensated and (robot_model != "urdf" or gravity <= 0.0):
        raise ConfigError(f"{SHARED}: arm.gravity_compensated: true needs robot.model: urdf (the URDF's gravity torque "
                          f"is subtracted) and robot.gravity_mps2 > 0, got robot.model: {robot_model}, "
                          f"robot.gravity_mps2: {gravity:g}")
    if idle == "hold" and driver != "external":
        raise ConfigError(f"{SHARED}: arm.idle: hold needs arm.driver: external; the simulator holds its own arm "
                          f"between iterations (use arm.idle: auto or zero)")
    if idle == "hold" and (robot_model != "urdf" or gravity <= 0.0) and not compensated:
        raise ConfigError(f"{SHARED}: arm.idle: hold commands the URDF's gravity torque: it needs robot.model: urdf and "
                          f"robot.gravity_mps2 > 0 (use arm.idle: auto or zero)")
    if reset == "sim" and driver != "sim":
        raise ConfigError(f"{SHARED}: arm.reset: sim resets through the simulator; with arm.driver: {driver} "
                          f"use arm.reset: trigger (a driver's home service) or homing")
    if reset == "trigger" and not service:
        raise ConfigError(f"{SHARED}: arm.reset: trigger needs arm.reset_service, the std_srvs/Trigger that homes the arm")
    homing = None
    if reset == "homing":
        if driver == "sim":
            raise ConfigError(f"{SHARED}: arm.reset: homing needs an arm that follows commands between iterations; "
                              f"the simulator holds its arm there (use arm.reset: sim)")
        home = _n(values, "arm.home_q_rad", n, SHARED)
        f = lambda key: float(values[key])  # type: ignore[arg-type]  # noqa: E731
        homing = HomingConfig(home_q_rad=home, kp=f("arm.homing.kp"), kd=f("arm.homing.kd"),
                              max_effort_nm=f("arm.homing.max_effort_nm"), tolerance_rad=f("arm.homing.tolerance_rad"),
                              tolerance_radps=f("arm.homing.tolerance_radps"), timeout_s=f("arm.homing.timeout_s"))
    return ArmConfig(
        driver=driver, reset=reset, reset_service=service, homing=homing, state_topic=str(values["state.topic"]),
        max_stamp_skew_s=float(values["state.max_stamp_skew_s"]),  # type: ignore[arg-type]
        max_age_samples=int(values["state.max_age_samples"]),  # type: ignore[arg-type]
        command_topic=str(values["command.topic"]), command_stamped=stamped,
        command_reliable=command_reliable(str(values["command.reliable"]), stamped),
        gravity_compensated=compensated, idle=idle_mode(idle, driver, gravity, compensated),
        hold_kd=float(values["arm.hold.kd"]),  # type: ignore[arg-type]
    )


def _urdf_source(values: dict[str, ParamValue]) -> UrdfSource:
    source = UrdfSource(path=str(values["robot.urdf_path"]), description=str(values["robot.description"]),
                        base_link=str(values["robot.base_link"]), tip_link=str(values["robot.tip_link"]))
    if not (source.path or source.description):
        raise ConfigError(f"{SHARED}: robot.model urdf needs robot.urdf_path or robot.description")
    for key, value in (("robot.base_link", source.base_link), ("robot.tip_link", source.tip_link)):
        if not value:
            raise ConfigError(f"{SHARED}: robot.model urdf needs {key}")
    return source


def _check_reference_within_limits(
    reference: CosineReference, names: Sequence[str], limits: Sequence[JointLimits]
) -> None:
    """q_d must stay inside each joint's URDF position limits and its speed below the velocity limit."""
    for name, lim, a, w, offset in zip(names, limits, reference.amplitude_rad, reference.angular_rate_radps,
                                       reference.offset_rad or (0.0,) * len(names)):
        low, high = offset - abs(a), offset + abs(a)
        if low < lim.lower_rad or high > lim.upper_rad:
            raise ConfigError(f"{SHARED}: the reference of joint {name} spans [{low:g}, {high:g}] rad, outside its limits "
                              f"[{lim.lower_rad:g}, {lim.upper_rad:g}] (reference.offset_rad, reference.amplitude_rad)")
        if abs(a * w) > lim.velocity_radps:
            raise ConfigError(f"{SHARED}: the reference of joint {name} reaches {abs(a * w):g} rad/s, above its velocity "
                              f"limit {lim.velocity_radps:g} (reference.amplitude_rad, reference.angular_rate_radps)")


def build_sim(values: dict[str, ParamValue], shared: SharedConfig) -> SimConfig:
    n = len(shared.joint_names)
    profile = PayloadProfile(
        mass0_kg=float(values["payload.mass0_kg"]),  # type: ignore[arg-type]
        rate_kgps=float(values["payload.rate_kgps"]),  # type: ignore[arg-type]
        radius_m=float(values["payload.radius_m"]),  # type: ignore[arg-type]
    )
    if profile.mass(shared.grid.period_s) < 0.0:
        raise ConfigError(f"{SIM}: payload.rate_kgps makes the payload mass negative before T")
    arm: TwoLinkArm | SerialChainArm
    if bool(values["plant.gravity_compensated"]) and (shared.robot_model != "urdf" or shared.gravity_mps2 <= 0.0):
        raise ConfigError(f"{SIM}: plant.gravity_compensated: true needs robot.model: urdf and robot.gravity_mps2 > 0, "
                          f"got robot.model: {shared.robot_model}, robot.gravity_mps2: {shared.gravity_mps2:g}")
    if isinstance(shared.geometry, TwoLinkGeometry):
        arm = TwoLinkArm(
            geometry=shared.geometry,
            p1=float(values["plant.p1"]),  # type: ignore[arg-type]
            p2=float(values["plant.p2"]),  # type: ignore[arg-type]
            p3=float(values["plant.p3"]),  # type: ignore[arg-type]
            payload=profile,
        )
    else:
        assert shared.urdf is not None
        com = _n(values, "payload.com_m", 3, SIM)
        arm = SerialChainArm(shared.urdf.load(shared.joint_names), ChainPayload(profile, (com[0], com[1], com[2])),
                             shared.geometry.gravity, armature_kgm2=_n(values, "plant.armature_kgm2", n, SIM),
                             gravity_compensated=bool(values["plant.gravity_compensated"]))
        _check_initial_state_within_limits(values, shared)
    return SimConfig(
        arm=arm,
        integrator=IntegratorConfig(dt_s=shared.grid.dt_s, substeps=int(values["integrator.substeps"])),  # type: ignore[arg-type]
        initial_state=InitialStateDistribution(
            q_base_rad=_n(values, "initial_state.q_base_rad", n, SIM),
            q_spread_rad=_n(values, "initial_state.q_spread_rad", n, SIM),
            dq_base_radps=_n(values, "initial_state.dq_base_radps", n, SIM),
            dq_spread_radps=_n(values, "initial_state.dq_spread_radps", n, SIM),
        ),
        disturbance=SinusoidalDisturbance(
            amplitude_nm=_n(values, "disturbance.amplitude_nm", n, SIM),
            frequency_hz=float(values["disturbance.frequency_hz"]),  # type: ignore[arg-type]
        ),
        mode=str(values["mode"]),
        watchdog_timeout_s=float(values["watchdog_timeout_s"]),  # type: ignore[arg-type]
    )


def _check_initial_state_within_limits(values: dict[str, ParamValue], shared: SharedConfig) -> None:
    n = len(shared.joint_names)
    base, spread = _n(values, "initial_state.q_base_rad", n, SIM), _n(values, "initial_state.q_spread_rad", n, SIM)
    for name, lim, b, r in zip(shared.joint_names, shared.joint_limits, base, spread):
        if b < lim.lower_rad or b + r > lim.upper_rad:
            raise ConfigError(f"{SIM}: initial positions of joint {name} span [{b:g}, {b + r:g}] rad, outside its limits "
                              f"[{lim.lower_rad:g}, {lim.upper_rad:g}] (initial_state.q_base_rad, initial_state.q_spread_rad)")


def build_controller(values: dict[str, ParamValue], shared: SharedConfig) -> ControllerConfig:
    n = len(shared.joint_names)
    f = lambda key: float(values[key])  # type: ignore[arg-type]  # noqa: E731
    sampling = SamplingConfig(mode=str(values["sampling.mode"]), inertia_bound_kgm2=f("sampling.inertia_bound_kgm2"))  # type: ignore[arg-type]
    gains = EtilcGains(
        t_eps_s=shared.t_eps_s, lam=f("gains.lambda"), gamma1=f("gains.gamma1"), gamma2=f("gains.gamma2"),
        gamma3=f("gains.gamma3"), mu=f("gains.mu"), eta_bar=f("gains.eta_bar"), sampling=sampling,
    )
    # PD feedback and learning gains of the baselines pdtype and qfiltered
    pd = lambda prefix: PDGains(kp=_n(values, f"{prefix}_p", n, CONTROLLER), kd=_n(values, f"{prefix}_d", n, CONTROLLER))  # noqa: E731
    feedback = PDGains(kp=_n(values, "feedback.kp", n, CONTROLLER), kd=_n(values, "feedback.kd", n, CONTROLLER))
    return ControllerConfig(
        law=str(values["law"]),
        gains=gains,
        ptype=PTypeGains(learning_gain=_n(values, "ptype.learning_gain", n, CONTROLLER)),
        rectified=RectifiedGains(
            t_eps_s=shared.t_eps_s, lam=f("gains.lambda"), gamma4=f("rectified.gamma4"),
            gamma5=f("rectified.gamma5"), theta_bar=f("rectified.theta_bar"),
            reference_velocity=str(values["rectified.reference_velocity"]), sampling=sampling,
            gravity_columns=str(values["rectified.gravity_columns"]),
        ),
        robust=RobustGains(gamma4=f("robust.gamma4"), nu=f("robust.nu"), d_bar=f("robust.d_bar")),
        pdtype=PDTypeGains(feedback=feedback, learning=pd("pdtype.learning")),
        qfiltered=QFilteredGains(feedback=feedback, learning=pd("qfiltered.learning"), cutoff_hz=f("qfiltered.cutoff_hz"),
                                 order=int(values["qfiltered.order"])),  # type: ignore[arg-type]
        checkpoint_dir=str(values["checkpoint_dir"]),
        theta0=_theta0(str(values["theta0"]), shared),
        replay=bool(values["replay"]),
    )


def _theta0(theta0: str, shared: SharedConfig) -> str:
    resolved = theta0_mode(theta0, shared.robot_model)
    if resolved == "model" and shared.chain is None:
        raise ConfigError(f"{CONTROLLER}: theta0: model starts theta at the URDF's inertial parameters: it needs "
                          f"robot.model: urdf (the paper's arm has no nominal parameters here; use zero or auto)")
    return resolved


def initial_theta(controller: ControllerConfig, shared: SharedConfig) -> np.ndarray | None:
    """theta_{-1} of (14) for `theta0: model`: the URDF's links' `pi`, then the armature at 0 (the
    layout of `ChainRegressorModel`'s theta); None for zero."""
    if controller.theta0 != "model" or shared.chain is None:
        return None
    return np.concatenate((shared.chain.link_parameters().ravel(), np.zeros(shared.chain.n_joints)))


def build_trial(values: dict[str, ParamValue]) -> TrialConfig:
    return TrialConfig(
        iterations=int(values["iterations"]),  # type: ignore[arg-type]
        seed=int(values["seed"]),  # type: ignore[arg-type]
        max_j_rad=float(values["abort.max_j_rad"]),  # type: ignore[arg-type]
        timeout_s=float(values["timeout_s"]),  # type: ignore[arg-type]
        first_iteration=int(values["first_iteration"]),  # type: ignore[arg-type]
    )


def build_launcher(values: dict[str, ParamValue]) -> LauncherConfig:
    discovery = str(values["discovery"])
    peers = tuple(str(p) for p in values["static_peers"] or ())  # type: ignore[union-attr]
    if discovery == "static" and not peers:
        raise ConfigError(f"{LAUNCHER}: discovery: static needs static_peers, the other hosts' addresses")
    floor = FloorCriterion(max_late_fraction=float(values["floor.max_late_fraction"]),  # type: ignore[arg-type]
                           max_stall_fraction=float(values["floor.max_stall_fraction"]))  # type: ignore[arg-type]
    return LauncherConfig(domain_id=int(values["domain_id"]), discovery=discovery, static_peers=peers,  # type: ignore[arg-type]
                          startup_timeout_s=float(values["startup_timeout_s"]),  # type: ignore[arg-type]
                          floor_duration_s=float(values["floor.duration_s"]), floor=floor)  # type: ignore[arg-type]


def _rectified_law(controller: ControllerConfig, shared: SharedConfig, common: dict[str, Any]) -> LearningLaw:
    if not isinstance(shared.geometry, TwoLinkGeometry):
        raise ConfigError(f"{CONTROLLER}: law rectified needs the lumped regressor (55) of robot.model two_link")
    return RectifiedLaw(model=rectified_geometry(controller, shared), gains=controller.rectified, **common)


# How each law of params.LAW_NAMES is built from the config; `common` is its reference and grid.
_LAW_BUILDERS: dict[str, Callable[[ControllerConfig, SharedConfig, dict[str, Any]], LearningLaw]] = {
    "etilc": lambda c, s, common: EtilcLaw(model=s.geometry, gains=c.gains, **common),
    "ptype": lambda c, s, common: PTypeLaw(n_joints=len(s.joint_names), gains=c.ptype, **common),
    "rectified": _rectified_law,
    "robust": lambda c, s, common: RobustLaw(model=s.geometry, gains=c.gains, robust=c.robust, **common),
    "iteration_domain": lambda c, s, common: IterationDomainLaw(model=s.geometry, gains=c.gains, **common),
    "time_domain": lambda c, s, common: TimeDomainLaw(model=s.geometry, gains=c.gains, **common),
    "pdtype": lambda c, s, common: PDTypeLaw(n_joints=len(s.joint_names), gains=c.pdtype, **common),
    "qfiltered": lambda c, s, common: QFilteredLaw(n_joints=len(s.joint_names), gains=c.qfiltered, **common),
}


def make_law(controller: ControllerConfig, shared: SharedConfig, law: str | None = None) -> LearningLaw:
    """The learning law named by the config (or `law`), knowing the arm by its geometry only."""
    name = law or controller.law
    build = _LAW_BUILDERS.get(name)
    if build is None:
        raise ConfigError(f"{CONTROLLER}: law must be one of {', '.join(LAW_NAMES)}, got {name!r}")
    try:
        built = build(controller, shared, {"reference": shared.reference, "grid": shared.grid})
    except LawError as err:  # a gain the law refuses, e.g. a Q filter cut-off past the Nyquist rate
        raise ConfigError(f"{CONTROLLER}: {err}") from err
    theta0 = initial_theta(controller, shared)
    theta = built.memory.signals.get("theta")
    if theta0 is not None and theta is not None and theta.shape[1] == theta0.size:
        theta[:] = theta0  # theta_{-1}(t) = theta0 on the whole grid: (14)'s pull and theta_0(0)
    return built


def rectified_geometry(controller: ControllerConfig, shared: SharedConfig) -> TwoLinkGeometry:
    """The geometry whose lumped regressor (55) Comparison B uses: the arm's, or with (55)'s g/l1 columns
    at g = 9.81 m/s^2 as printed (`rectified.gravity_columns: printed`)."""
    if controller.rectified.gravity_columns == "printed":
        return dataclasses.replace(shared.geometry, gravity_mps2=PRINTED_GRAVITY_MPS2)
    return shared.geometry


def command_line_overrides(
    *, law: str | None = None, iterations: int | None = None, seed: int | None = None, mode: str | None = None
) -> dict[str, dict[str, object]]:
    """The choices `etilc offline` and `etilc launch` take on the command line, as config sections."""
    over: dict[str, dict[str, object]] = {SIM: {}, CONTROLLER: {}, TRIAL: {}}
    for section, key, value in ((SIM, "mode", mode), (TRIAL, "iterations", iterations), (TRIAL, "seed", seed),
                                (CONTROLLER, "law", law)):
        if value is not None:
            over[section][key] = value
    return over


# -- files ------------------------------------------------------------------------------
class _NodeParameterDumper(yaml.SafeDumper):
    """Quotes every string rcl would not read back as that string (`'1e-3'`, `'yes'`, `'5'`)."""


_PLAIN_NAME = re.compile(r"[A-Za-z_/][A-Za-z0-9_./*-]*")


def _represent_str(dumper: yaml.SafeDumper, data: str) -> yaml.ScalarNode:
    plain = _PLAIN_NAME.fullmatch(data) is not None and rcl_scalar(data) == data
    return dumper.represent_scalar("tag:yaml.org,2002:str", data, style=None if plain else "'")


_NodeParameterDumper.add_representer(str, _represent_str)


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for name, value in flat.items():
        *parents, leaf = name.split(".")
        branch = tree
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = value
    return tree


def node_parameter_document(config: ExperimentConfig, extra: dict[str, dict[str, Any]] | None = None) -> str:
    """A ROS 2 parameter file holding every validated value of `config`, each of its declared type.

    Give the nodes this file (and not the user's files): every value there already has the type
    the node declares (an integer written for a float is a float here, `[1, 0.8]` is
    `[1.0, 0.8]`, which rcl's parser refuses as a mixed list), so what `etilc offline`
    accepts starts the nodes too. `extra` adds keys per section (e.g. `use_sim_time`).
    """
    doc: dict[str, Any] = {}
    for section, values in config.raw.items():
        # [] is left out: rcl's parser gives `[]` no type, and the node's default is the same (declare_table)
        params = _nest({k: v for k, v in values.items() if v != []})
        params.update((extra or {}).get(section, {}))
        doc[section] = {"ros__parameters": params}
    for section, values in (extra or {}).items():
        doc.setdefault(section, {"ros__parameters": dict(values)})
    return yaml.dump(doc, Dumper=_NodeParameterDumper, sort_keys=False, default_flow_style=None, width=4096)


def write_node_parameter_file(
    path: str | os.PathLike[str], config: ExperimentConfig, extra: dict[str, dict[str, Any]] | None = None
) -> Path:
    """`node_parameter_document(config, extra)` written to `path`; returns the path."""
    target = Path(path)
    target.write_text(node_parameter_document(config, extra), encoding="utf-8")
    return target


def read_parameter_file(path: str | os.PathLike[str]) -> dict[str, dict[str, object]]:
    """Flat values per section of a ROS 2 parameter file, checked for shape (not values)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read config {path}: {err.strerror}") from err
    try:
        tree = load_ros_yaml(text) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from err
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    if not isinstance(tree, dict):
        raise ConfigError(f"{path}: expected a mapping of node sections")
    sections: dict[str, dict[str, object]] = {}
    for section, body in tree.items():
        if section not in TABLES:
            raise ConfigError(f"{path}: unknown section {section!r} (known: {', '.join(TABLES)})")
        if not isinstance(body, dict) or set(body) != {"ros__parameters"}:
            raise ConfigError(f"{path}: section {section!r} must hold exactly 'ros__parameters:'")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ConfigError(f"{path}: {section}.ros__parameters must be a mapping")
        flat = flatten(params)
        motion = flat.get("reference.file")
        if isinstance(motion, str) and motion:  # relative to this file; the nodes get it resolved
            flat["reference.file"] = resolve_motion_path(motion, Path(path).parent)
        sections[section] = flat
    return sections


def config_from_sections(
    sections: dict[str, dict[str, object]], sources: Sequence[str] = (), overrides: dict[str, dict[str, object]] | None = None
) -> ExperimentConfig:
    merged = {name: dict(sections.get(name, {})) for name in TABLES}
    for name, values in (overrides or {}).items():
        merged[name].update(values)
    raw = {name: validate_section(name, merged[name]) for name in TABLES}
    shared = build_shared(raw[SHARED])
    sim = build_sim(raw[SIM], shared)
    check_motion(shared, sim.arm)  # a file motion is refused here, before any process starts
    if shared.arm.driver == "external" and sim.mode == "lockstep":
        raise ConfigError(f"{SIM}: mode lockstep steps the simulator; with arm.driver: external the arm runs on its "
                          f"own clock (use mode realtime)")
    return ExperimentConfig(
        shared=shared,
        sim=sim,
        controller=build_controller(raw[CONTROLLER], shared),
        trial=build_trial(raw[TRIAL]),
        launcher=build_launcher(raw[LAUNCHER]),
        raw=raw,
        sources=tuple(sources),
    )


def load_config(
    paths: Sequence[str | os.PathLike[str]], overrides: dict[str, dict[str, object]] | None = None
) -> ExperimentConfig:
    """Read and validate parameter files, later files overriding earlier ones key by key."""
    sections: dict[str, dict[str, object]] = {}
    for path in paths:
        for name, values in read_parameter_file(path).items():
            sections.setdefault(name, {}).update(values)
    return config_from_sections(sections, [str(p) for p in paths], overrides)
