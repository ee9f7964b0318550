"""load_config: ROS 2 parameter files validated against the parameter tables."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import pytest

from tests import domains

from etilc_ros.config import load_config, load_ros_yaml, make_law, node_parameter_document, rcl_scalar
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
    """No file at all yields the same experiment as paper.yaml, but for the abort bound: the file
    keeps its 1e4 N m, unset it is 10 times the largest effort limit (800 N m)."""
    empty, paper = load_config([]), load_config([PAPER])
    assert (empty.raw["/**"].pop("abort.max_tau_nm"), paper.raw["/**"].pop("abort.max_tau_nm")) == (0.0, 1.0e4)
    assert empty.raw == paper.raw
    assert empty.controller.gains == EtilcGains()


def test_the_dataclass_defaults_are_the_tables() -> None:
    """Each config and gains dataclass built with its defaults is what the tables' defaults build."""
    from etilc_ros.config import ArmConfig, EffortLimits, FloorCriterion, HomingConfig, LauncherConfig, TrialConfig
    from etilc_ros.laws import (
        CosineReference,
        PTypeGains,
        QFilteredGains,
        RectifiedGains,
        RobustGains,
        SamplingConfig,
        TrialGrid,
    )

    empty = load_config([])
    shared, controller = empty.shared, empty.controller
    assert shared.arm == ArmConfig() and shared.arm.command_reliable is False  # auto, stamped commands
    assert shared.limits.rate_nm_per_s == EffortLimits(effort_nm=()).rate_nm_per_s
    assert shared.grid == TrialGrid()
    reference = CosineReference()
    assert (shared.reference.amplitude_rad, shared.reference.angular_rate_radps) == (
        reference.amplitude_rad, reference.angular_rate_radps)
    default_shared = type(shared)(joint_names=shared.joint_names, grid=shared.grid, t_eps_s=shared.t_eps_s,
                                  geometry=shared.geometry, reference=shared.reference)
    assert (default_shared.max_tau_nm, default_shared.max_bad_samples, default_shared.max_retries,
            default_shared.robot_model) == (shared.max_tau_nm, shared.max_bad_samples, shared.max_retries,
                                            shared.robot_model)
    assert controller.gains == EtilcGains() and controller.gains.sampling == SamplingConfig()
    assert controller.ptype == PTypeGains() and controller.robust == RobustGains()
    assert controller.rectified == RectifiedGains()
    # qfiltered's cut-off was once 5 Hz in the dataclass and 3 Hz in the table
    pd = controller.qfiltered
    assert pd == QFilteredGains(feedback=pd.feedback, learning=pd.learning) and pd.cutoff_hz == 3.0
    assert empty.trial == TrialConfig(iterations=empty.trial.iterations, seed=empty.trial.seed,
                                      max_j_rad=empty.trial.max_j_rad, timeout_s=empty.trial.timeout_s)
    assert empty.launcher == LauncherConfig(domain_id=empty.launcher.domain_id)
    assert empty.launcher.floor == FloorCriterion()
    homing = load_config([], {"/**": {"arm.driver": "external", "arm.reset": "homing", "arm.home_q_rad": [1.0, 0.8]},
                              "etilc_sim": {"mode": "realtime"}}).shared.arm.homing
    assert homing == HomingConfig(home_q_rad=(1.0, 0.8))


def test_the_physics_defaults_equal_the_tables() -> None:
    """etilc_sim imports nothing of etilc_ros (the physics has no config), so its dataclasses keep
    their own defaults; they are the tables' (the paper's arm, payload, initial states)."""
    from etilc_ros.params import table_default
    from etilc_sim import IntegratorConfig, PayloadProfile, TwoLinkGeometry
    from etilc_sim.serial_arm import ChainPayload
    from etilc_sim.simulation import InitialStateDistribution, SinusoidalDisturbance

    assert IntegratorConfig() == IntegratorConfig(dt_s=table_default("trial.dt_s"),
                                                  substeps=table_default("integrator.substeps"))
    assert PayloadProfile() == PayloadProfile(table_default("payload.mass0_kg"), table_default("payload.rate_kgps"),
                                              table_default("payload.radius_m"))
    assert ChainPayload().com_m == table_default("payload.com_m")
    assert InitialStateDistribution() == InitialStateDistribution(*(table_default(f"initial_state.{key}") for key in (
        "q_base_rad", "q_spread_rad", "dq_base_radps", "dq_spread_radps")))
    assert SinusoidalDisturbance() == SinusoidalDisturbance(table_default("disturbance.amplitude_nm"),
                                                            table_default("disturbance.frequency_hz"))
    lengths = table_default("robot.link_lengths_m")
    assert TwoLinkGeometry() == TwoLinkGeometry(lengths[0], lengths[1], table_default("robot.gravity_mps2"))


@pytest.mark.parametrize(("reliable", "stamped", "expected"), [
    ("auto", True, False), ("auto", False, True), (True, True, True), ("true", True, True), (False, False, False),
    ("false", False, False)])
def test_command_reliable_auto_true_or_false(reliable: object, stamped: bool, expected: bool) -> None:
    """`auto`: reliable exactly when unstamped; YAML's true and false are the words true and false."""
    config = load_config([PAPER], {"/**": {"command.reliable": reliable, "command.stamped": stamped}})
    assert config.shared.arm.command_reliable is expected
    assert config.raw["/**"]["command.reliable"] == str(reliable).lower()


def test_command_reliable_refuses_other_words(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        load_with(tmp_path, section("/**", "command: {reliable: 'maybe'}"))
    assert str(err.value).endswith("/**: command.reliable must be one of 'auto', 'true', 'false', got 'maybe'")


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
        r"etilc_controller: gains\.gamma1 must be a number in \(0, inf\), got the string 'fast'",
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
        r"/\*\*: joint_names must be a list of str, got the string 'joint1'",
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


# -- parity with the nodes: a file means to `offline` what it means to rcl ---------------------
RCL_SCALARS = ["2", "-0", "+3", "0x10", "0X1F", "010", "08", "1e-3", "1E3", "+.5e+2", "1.", ".5", "1_000", "1:30",
               "2024-01-01", "yes", "Off", "TRUE", "tRue", "y", ".inf", "-.Inf", "inf", "Infinity", "nan", ".NaN",
               "1e999", "1e-400", "0x1p3", "0x1.8", "99999999999999999999", "null", "~", "abc", "'5'", '"1e-3"',
               "'yes'"]


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return type(a) is type(b) and a == b


def test_scalars_are_typed_as_rcl_types_them(tmp_path: Path) -> None:
    """Every scalar above read by rcl's own parser (through rclpy) and by `load_ros_yaml`: the same values."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    text = "/**:\n  ros__parameters:\n" + "".join(f"    k{i}: {v}\n" for i, v in enumerate(RCL_SCALARS))
    path = overlay(tmp_path, text)
    ours = load_ros_yaml(text)["/**"]["ros__parameters"]  # type: ignore[index]
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(args=["test", "--ros-args", "--params-file", str(path)], context=context,
               domain_id=domains.claim(100, 200))
    try:
        node = Node("probe", context=context, automatically_declare_parameters_from_overrides=True)
        theirs = {f"k{i}": node.get_parameter(f"k{i}").value for i in range(len(RCL_SCALARS))}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    differ = {RCL_SCALARS[int(k[1:])]: (theirs[k], ours[k]) for k in theirs if not _same(theirs[k], ours[k])}
    assert differ == {}
    assert rcl_scalar("1e-3") == 0.001 and rcl_scalar("1_000") == "1_000" and rcl_scalar("010") == 8


def test_a_number_in_exponent_form_an_integer_for_a_float_and_a_mixed_list(tmp_path: Path) -> None:
    config = load_with(tmp_path, section("/**", "trial: {period_s: 2, dt_s: 1e-3}\nrobot: {link_lengths_m: [1, 0.8]}"))
    assert config.shared.grid.dt_s == 0.001 and config.shared.grid.period_s == 2.0
    assert config.raw["/**"]["trial.period_s"] == 2.0 and type(config.raw["/**"]["trial.period_s"]) is float
    assert config.raw["/**"]["robot.link_lengths_m"] == [1.0, 0.8]
    assert all(type(x) is float for x in config.raw["/**"]["robot.link_lengths_m"])  # type: ignore[union-attr]


def test_a_quoted_number_is_a_string_and_refused_where_a_number_is_expected(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"/\*\*: trial\.dt_s must be a number in \(0, 0\.1\], got the string '1e-3'"):
        load_with(tmp_path, section("/**", "trial: {dt_s: '1e-3'}"))


def test_a_number_where_a_string_is_expected(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        load_with(tmp_path, section("etilc_controller", "checkpoint_dir: 5"))
    assert str(err.value) == "etilc_controller: checkpoint_dir must be a string (quote it in YAML), got 5"


def test_a_key_without_a_value(tmp_path: Path) -> None:
    path = overlay(tmp_path, section("etilc_controller", "checkpoint_dir:"))
    with pytest.raises(ConfigError, match=rf"{re.escape(str(path))}: a key has no value"):
        load_config([PAPER, path])


PARITY_OVERLAY = section(
    "/**", "trial: {period_s: 2, dt_s: 1e-3, t_eps_s: 1}\nrobot:\n  link_lengths_m: [1, 0.8]\n  description: |\n"
    "    <robot name='x'>\n      'quoted': yes\n    </robot>\ncommand: {reliable: true}\n") + section(
    "etilc_sim", "initial_state: {q_base_rad: [1, 0]}\nwatchdog_timeout_s: 1\nmode: lockstep") + section(
    "etilc_controller", "checkpoint_dir: '1e-3'\nptype: {learning_gain: [1, 1]}")


def test_the_nodes_declare_what_offline_accepts(tmp_path: Path) -> None:
    """The generated node parameter file of a config that only `offline` could read as such (integers for
    floats, a mixed list rcl refuses, `1e-3`, a string that looks like a number) starts every node's tables
    with exactly the offline values, and reads back into the same config."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from etilc_ros.nodes.common import declare_table
    from etilc_ros.params import TABLES

    config = load_with(tmp_path, PARITY_OVERLAY)
    generated = overlay(tmp_path, node_parameter_document(config, {"etilc_sim": {"use_sim_time": False}}),
                        "nodes.yaml")
    plain = overlay(tmp_path, node_parameter_document(config), "plain.yaml")
    assert load_config([plain]).raw == config.raw  # offline reads the generated file alike
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(args=["test", "--ros-args", "--params-file", str(generated)], context=context,
               domain_id=domains.claim(100, 200))
    try:
        for node_name in ("etilc_sim", "etilc_controller", "etilc_trial_manager"):
            node = Node(node_name, context=context)
            try:
                assert declare_table(node, TABLES["/**"], "/**") == config.raw["/**"]
                declared = declare_table(node, TABLES[node_name], node_name)
                assert declared == config.raw[node_name]
                assert all(_same(v, config.raw[node_name][k]) for k, v in declared.items() if not isinstance(v, list))
            finally:
                node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert config.controller.checkpoint_dir == "1e-3"
    assert config.raw["/**"]["command.reliable"] == "true" and "reliable: 'true'" in generated.read_text()
    assert config.shared.grid.period_s == 2.0 and config.raw["/**"]["robot.link_lengths_m"] == [1.0, 0.8]
    assert config.raw["/**"]["robot.description"] == "<robot name='x'>\n  'quoted': yes\n</robot>\n"


def test_the_law_choices_and_the_keys_of_each_law_agree_with_the_tables() -> None:
    from etilc_ros import params
    from etilc_ros.params import CONTROLLER_PARAMS, LAW_KEYS

    # one list: the laws package, the `law` parameter's choices and --law all take params.LAW_NAMES
    assert LAW_NAMES is params.LAW_NAMES and LAW_NAMES == tuple(LAW_KEYS)
    from etilc_ros import config as config_module

    assert tuple(config_module._LAW_BUILDERS) == LAW_NAMES  # make_law builds every law, no other
    assert next(spec for spec in CONTROLLER_PARAMS if spec.name == "law").choices == LAW_NAMES
    names = {spec.name for spec in CONTROLLER_PARAMS}
    assert all(set(keys) <= names for keys in LAW_KEYS.values())
    used = set().union(*LAW_KEYS.values())
    assert names - used == {"law", "checkpoint_dir", "replay"}  # every other controller key belongs to some law
