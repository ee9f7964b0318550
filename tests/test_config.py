"""load_config: ROS 2 parameter files validated against the parameter tables."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from etilc_ros.config import load_config, make_law
from etilc_ros.laws import (
    LAW_NAMES,
    EtilcGains,
    EtilcLaw,
    IterationDomainLaw,
    PDTypeLaw,
    PTypeLaw,
    QFilteredLaw,
    RectifiedLaw,
    RobustLaw,
    TimeDomainLaw,
)
from etilc_ros.params import ConfigError

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "config" / "paper.yaml"


def overlay(tmp_path: Path, text: str, name: str = "overlay.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def section(name: str, body: str) -> str:
    indented = "\n".join("    " + line for line in body.strip("\n").splitlines())
    return f"{name}:\n  ros__parameters:\n{indented}\n"


def load_with(tmp_path: Path, text: str):
    return load_config([PAPER, overlay(tmp_path, text)])


def test_paper_config_holds_the_papers_values() -> None:
    config = load_config([PAPER])
    assert config.controller.law == "etilc"
    gains = config.controller.gains
    assert (gains.t_eps_s, gains.lam, gains.gamma1, gains.gamma2, gains.gamma3, gains.mu, gains.eta_bar) == (
        0.6, 5.0, 5.0, 2.0, 2.0, 0.9, 30.0
    )
    assert config.controller.rectified.gamma4 == 5.0 and config.controller.rectified.gamma5 == 2.0
    assert config.controller.ptype.learning_gain == (0.9, 0.9)
    assert config.shared.grid.period_s == 5.0 and config.shared.grid.dt_s == 0.001
    arm = config.sim.arm
    assert (arm.p1, arm.p2, arm.p3) == (3.4, 0.2, 0.15)
    assert (arm.geometry.l1_m, arm.geometry.l2_m, arm.geometry.gravity_mps2) == (1.0, 0.6, 0.0)
    assert (arm.payload.mass0_kg, arm.payload.rate_kgps, arm.payload.radius_m) == (0.0, 0.3, 0.1)
    assert config.trial.iterations == 20 and config.trial.seed == 0
    assert config.sources == (str(PAPER),)


def test_defaults_are_the_papers() -> None:
    """No file at all yields the same experiment as paper.yaml."""
    empty = load_config([])
    assert empty.raw == load_config([PAPER]).raw
    assert empty.controller.gains == EtilcGains()


def test_later_files_override_key_by_key(tmp_path: Path) -> None:
    config = load_with(tmp_path, section("etilc_controller", "gains:\n  gamma1: 7.5"))
    assert config.controller.gains.gamma1 == 7.5
    assert config.controller.gains.gamma2 == 2.0  # the rest of the section stays


def test_overrides_win_over_files() -> None:
    config = load_config([PAPER], {"etilc_trial_manager": {"iterations": 3}})
    assert config.trial.iterations == 3


def test_overlays_of_the_repo() -> None:
    constant = load_config([PAPER, REPO / "config" / "constant_payload.yaml"])
    assert constant.sim.arm.payload.rate_kgps == 0.0 and constant.sim.arm.payload.mass0_kg == 0.75
    disturbed = load_config([PAPER, REPO / "config" / "disturbed.yaml"])
    assert disturbed.sim.disturbance.amplitude_nm == (0.5, 0.5) and disturbed.sim.disturbance.active


@pytest.mark.parametrize(
    ("name", "law_type"),
    [("etilc", EtilcLaw), ("ptype", PTypeLaw), ("rectified", RectifiedLaw), ("robust", RobustLaw),
     ("iteration_domain", IterationDomainLaw), ("time_domain", TimeDomainLaw), ("pdtype", PDTypeLaw),
     ("qfiltered", QFilteredLaw)],
)
def test_make_law(name: str, law_type: type) -> None:
    config = load_config([PAPER])
    law = make_law(config.controller, config.shared, name)
    assert type(law) is law_type and law.name == name


def test_make_law_rejects_an_unknown_law() -> None:
    config = load_config([PAPER])
    expected = r"law must be one of etilc, ptype, rectified, robust, iteration_domain, time_domain, pdtype, qfiltered, got 'pid'"
    with pytest.raises(ConfigError, match=expected):
        make_law(config.controller, config.shared, "pid")


# -- every error path: a ConfigError that names the key and what is allowed ------------------
ERRORS = [
    pytest.param(
        section("etilc_controller", "gains:\n  gamma9: 1.0"),
        r"etilc_controller: unknown key 'gains\.gamma9' \(known: .*gains\.gamma1.*\)",
        id="unknown key",
    ),
    pytest.param(
        section("etilc_controller", "gains:\n  gamma1: fast"),
        r"etilc_controller: gains\.gamma1 must be a number in \(0, inf\), got 'fast'",
        id="wrong type: string for float",
    ),
    pytest.param(
        section("etilc_controller", "gains:\n  gamma2: true"),
        r"etilc_controller: gains\.gamma2 must be a number in \(0, inf\), got True",
        id="wrong type: bool for float",
    ),
    pytest.param(
        section("etilc_trial_manager", "iterations: 2.5"),
        r"etilc_trial_manager: iterations must be an integer in \[1, 100000\], got 2\.5",
        id="wrong type: float for int",
    ),
    pytest.param(
        section("/**", "joint_names: joint1"),
        r"/\*\*: joint_names must be a list of str, got 'joint1'",
        id="wrong type: scalar for list",
    ),
    pytest.param(
        section("etilc_controller", "gains:\n  gamma1: -5.0"),
        r"etilc_controller: gains\.gamma1 must be in \(0, inf\), got -5\.0",
        id="negative gain",
    ),
    pytest.param(
        section("etilc_controller", "gains:\n  lambda: 0.0"),
        r"etilc_controller: gains\.lambda must be in \(0, inf\), got 0\.0",
        id="zero lambda",
    ),
    pytest.param(
        section("etilc_controller", "ptype:\n  learning_gain: [0.9, -0.9]"),
        r"etilc_controller: ptype\.learning_gain must be in \[0, inf\), got -0\.9",
        id="negative element of a gain vector",
    ),
    pytest.param(
        section("etilc_controller", "gains:\n  mu: 1.0"),
        r"etilc_controller: gains\.mu must be in \(0, 1\), got 1\.0",
        id="mu = 1",
    ),
    pytest.param(
        section("etilc_controller", "gains:\n  mu: 0.0"),
        r"etilc_controller: gains\.mu must be in \(0, 1\), got 0\.0",
        id="mu = 0",
    ),
    pytest.param(
        section("etilc_controller", "gains:\n  mu: 1.5"),
        r"etilc_controller: gains\.mu must be in \(0, 1\), got 1\.5",
        id="mu > 1",
    ),
    pytest.param(
        section("/**", "trial:\n  t_eps_s: 6.0"),
        r"/\*\*: trial\.t_eps_s must be in \(0, trial\.period_s=5\), got 6",
        id="t_eps > T",
    ),
    pytest.param(
        section("/**", "trial:\n  t_eps_s: 5.0"),
        r"/\*\*: trial\.t_eps_s must be in \(0, trial\.period_s=5\), got 5",
        id="t_eps = T",
    ),
    pytest.param(
        section("/**", "trial:\n  t_eps_s: 0.0"),
        r"/\*\*: trial\.t_eps_s must be in \(0, trial\.period_s=5\), got 0",
        id="t_eps = 0",
    ),
    pytest.param(
        section("/**", "robot:\n  link_lengths_m: [1.0]"),
        r"/\*\*: robot\.link_lengths_m must have 2 elements \(one per joint\), got 1",
        id="wrong vector length",
    ),
    pytest.param(
        section("etilc_sim", "initial_state:\n  q_base_rad: [1.0, 0.8, 0.1]"),
        r"etilc_sim: initial_state\.q_base_rad must have 2 elements \(one per joint\), got 3",
        id="wrong vector length, sim",
    ),
    pytest.param(
        section("etilc_controller", "sampling:\n  mode: explicit"),
        r"etilc_controller: sampling\.mode must be one of 'implicit', 'literal', got 'explicit'",
        id="not one of the choices",
    ),
    pytest.param(
        section("etilc_controller", "rectified:\n  reference_velocity: slotine"),
        r"rectified\.reference_velocity must be one of 'literal', 'filtered', got 'slotine'",
        id="not one of the choices, rectified",
    ),
    pytest.param(
        section("/**", "trial:\n  dt_s: 0.0003"),
        r"/\*\*: trial\.period_s=5\.0 is not a whole number of dt_s=0\.0003",
        id="period not a multiple of dt",
    ),
    pytest.param(
        section("etilc_sim", "payload:\n  rate_kgps: -1.0"),
        r"etilc_sim: payload\.rate_kgps makes the payload mass negative before T",
        id="payload mass negative",
    ),
    pytest.param(
        section("/**", "robot:\n  gravity_mps2: .nan"),
        r"/\*\*: robot\.gravity_mps2 must be finite, got nan",
        id="not finite",
    ),
    pytest.param(
        section("/**", "joint_names: [a, a]"),
        r"/\*\*: joint_names must be unique, got \['a', 'a'\]",
        id="joint names not unique",
    ),
]


@pytest.mark.parametrize(("text", "message"), ERRORS)
def test_invalid_values(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_with(tmp_path, text)


def test_unknown_section(tmp_path: Path) -> None:
    path = overlay(tmp_path, section("etilc_planner", "speed: 1.0"))
    with pytest.raises(ConfigError, match=rf"{re.escape(str(path))}: unknown section 'etilc_planner' \(known: /\*\*, "
                                          r"etilc_sim, etilc_controller, etilc_trial_manager, etilc_launcher\)"):
        load_config([PAPER, path])


def test_malformed_yaml(tmp_path: Path) -> None:
    path = overlay(tmp_path, "etilc_controller:\n  ros__parameters:\n    gains: {lambda: 5.0\n")
    with pytest.raises(ConfigError, match=rf"{re.escape(str(path))}: not valid YAML"):
        load_config([PAPER, path])


def test_section_without_ros_parameters(tmp_path: Path) -> None:
    path = overlay(tmp_path, "etilc_sim:\n  params:\n    mode: lockstep\n")
    with pytest.raises(ConfigError, match=r"section 'etilc_sim' must hold exactly 'ros__parameters:'"):
        load_config([path])


def test_top_level_not_a_mapping(tmp_path: Path) -> None:
    path = overlay(tmp_path, "- 1\n- 2\n")
    with pytest.raises(ConfigError, match=r"expected a mapping of node sections"):
        load_config([path])


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cannot read config .*absent\.yaml"):
        load_config([tmp_path / "absent.yaml"])


def test_config_error_is_a_value_error() -> None:
    assert issubclass(ConfigError, ValueError)


def test_the_law_choices_and_the_keys_of_each_law_agree_with_the_tables() -> None:
    from etilc_ros.params import CONTROLLER_PARAMS, LAW_CHOICES, LAW_KEYS

    assert LAW_CHOICES == LAW_NAMES and set(LAW_KEYS) == set(LAW_NAMES)
    names = {spec.name for spec in CONTROLLER_PARAMS}
    assert all(set(keys) <= names for keys in LAW_KEYS.values())
    used = set().union(*LAW_KEYS.values())
    assert names - used == {"law", "checkpoint_dir"}  # every other controller key belongs to some law
