"""Typed, frozen configuration built from the parameter tables, and the objects it describes.

`load_config(paths)` reads one or more ROS 2 parameter files (later ones override earlier ones),
validates every key against `etilc_ros.params`, and returns an `ExperimentConfig`. The nodes
build the same `ExperimentConfig` sections from their declared parameters.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import yaml

from etilc_ros.laws import (
    CosineReference,
    LAW_NAMES,
    EtilcGains,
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
    TimeDomainLaw,
    TrialGrid,
)
from etilc_ros.laws.rectified import PRINTED_GRAVITY_MPS2
from etilc_ros.params import (
    CONTROLLER,
    LAUNCHER,
    SHARED,
    SIM,
    TABLES,
    TRIAL,
    ConfigError,
    ParamValue,
    flatten,
    validate_section,
)
from etilc_sim import IntegratorConfig, PayloadProfile, TwoLinkArm, TwoLinkGeometry
from etilc_sim.simulation import InitialStateDistribution, SinusoidalDisturbance


@dataclass(frozen=True)
class SharedConfig:
    joint_names: tuple[str, ...]
    grid: TrialGrid
    t_eps_s: float
    geometry: TwoLinkGeometry
    reference: CosineReference
    command_stamped: bool = True
    command_topic: str = "/etilc/effort_command"
    max_tau_nm: float = 1.0e4


@dataclass(frozen=True)
class SimConfig:
    arm: TwoLinkArm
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


@dataclass(frozen=True)
class TrialConfig:
    iterations: int
    seed: int
    max_j_rad: float
    timeout_s: float


@dataclass(frozen=True)
class LauncherConfig:
    domain_id: int
    localhost_only: bool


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
    if n != 2:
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
    lengths = _n(values, "robot.link_lengths_m", n, SHARED)
    geometry = TwoLinkGeometry(l1_m=lengths[0], l2_m=lengths[1], gravity_mps2=float(values["robot.gravity_mps2"]))  # type: ignore[arg-type]
    reference = CosineReference(
        amplitude_rad=_n(values, "reference.amplitude_rad", n, SHARED),
        angular_rate_radps=_n(values, "reference.angular_rate_radps", n, SHARED),
    )
    return SharedConfig(
        joint_names=names, grid=grid, t_eps_s=t_eps, geometry=geometry, reference=reference,
        command_stamped=bool(values["command.stamped"]), command_topic=str(values["command.topic"]),
        max_tau_nm=float(values["abort.max_tau_nm"]),  # type: ignore[arg-type]
    )


def build_sim(values: dict[str, ParamValue], shared: SharedConfig) -> SimConfig:
    n = len(shared.joint_names)
    arm = TwoLinkArm(
        geometry=shared.geometry,
        p1=float(values["plant.p1"]),  # type: ignore[arg-type]
        p2=float(values["plant.p2"]),  # type: ignore[arg-type]
        p3=float(values["plant.p3"]),  # type: ignore[arg-type]
        payload=PayloadProfile(
            mass0_kg=float(values["payload.mass0_kg"]),  # type: ignore[arg-type]
            rate_kgps=float(values["payload.rate_kgps"]),  # type: ignore[arg-type]
            radius_m=float(values["payload.radius_m"]),  # type: ignore[arg-type]
        ),
    )
    if arm.payload.mass(shared.grid.period_s) < 0.0:
        raise ConfigError(f"{SIM}: payload.rate_kgps makes the payload mass negative before T")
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
    )


def build_trial(values: dict[str, ParamValue]) -> TrialConfig:
    return TrialConfig(
        iterations=int(values["iterations"]),  # type: ignore[arg-type]
        seed=int(values["seed"]),  # type: ignore[arg-type]
        max_j_rad=float(values["abort.max_j_rad"]),  # type: ignore[arg-type]
        timeout_s=float(values["timeout_s"]),  # type: ignore[arg-type]
    )


def build_launcher(values: dict[str, ParamValue]) -> LauncherConfig:
    return LauncherConfig(domain_id=int(values["domain_id"]), localhost_only=bool(values["localhost_only"]))  # type: ignore[arg-type]


def make_law(controller: ControllerConfig, shared: SharedConfig, law: str | None = None) -> LearningLaw:
    """The learning law named by the config (or `law`), knowing the arm by its geometry only."""
    name = law or controller.law
    common = {"reference": shared.reference, "grid": shared.grid}
    if name == "etilc":
        return EtilcLaw(model=shared.geometry, gains=controller.gains, **common)
    if name == "ptype":
        return PTypeLaw(n_joints=len(shared.joint_names), gains=controller.ptype, **common)
    if name == "rectified":
        return RectifiedLaw(model=rectified_geometry(controller, shared), gains=controller.rectified, **common)
    if name == "robust":
        return RobustLaw(model=shared.geometry, gains=controller.gains, robust=controller.robust, **common)
    if name == "iteration_domain":
        return IterationDomainLaw(model=shared.geometry, gains=controller.gains, **common)
    if name == "time_domain":
        return TimeDomainLaw(model=shared.geometry, gains=controller.gains, **common)
    n = len(shared.joint_names)
    try:
        if name == "pdtype":
            return PDTypeLaw(n_joints=n, gains=controller.pdtype, **common)
        if name == "qfiltered":
            return QFilteredLaw(n_joints=n, gains=controller.qfiltered, **common)
    except ValueError as err:
        raise ConfigError(f"{CONTROLLER}: {err}") from err
    raise ConfigError(f"{CONTROLLER}: law must be one of {', '.join(LAW_NAMES)}, got {name!r}")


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
def read_parameter_file(path: str | os.PathLike[str]) -> dict[str, dict[str, object]]:
    """Flat values per section of a ROS 2 parameter file, checked for shape (not values)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read config {path}: {err.strerror}") from err
    try:
        tree = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from err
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
        sections[section] = flatten(params)
    return sections


def config_from_sections(
    sections: dict[str, dict[str, object]], sources: Sequence[str] = (), overrides: dict[str, dict[str, object]] | None = None
) -> ExperimentConfig:
    merged = {name: dict(sections.get(name, {})) for name in TABLES}
    for name, values in (overrides or {}).items():
        merged[name].update(values)
    raw = {name: validate_section(name, merged[name]) for name in TABLES}
    shared = build_shared(raw[SHARED])
    return ExperimentConfig(
        shared=shared,
        sim=build_sim(raw[SIM], shared),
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
