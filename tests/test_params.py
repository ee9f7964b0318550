"""The parameter tables: specs, ranges and their messages."""

from __future__ import annotations

import array
import contextlib
import os
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from tests import domains
from etilc_ros.params import TABLES, ConfigError, ParamSpec, defaults, flatten, validate_section


def test_every_default_validates() -> None:
    for section, table in TABLES.items():
        names = [spec.name for spec in table]
        assert len(names) == len(set(names)), section
        assert validate_section(section, {}) == defaults(section)
        for spec in table:
            assert spec.validate(spec.default, section) == spec.default
            assert spec.description


def test_flatten() -> None:
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": "x"}) == {"a.b": 1, "a.c.d": [1, 2], "e": "x"}


@pytest.mark.parametrize(
    ("spec", "text"),
    [
        (ParamSpec("x", "float", 1.0, "d", 0.0, 1.0, low_open=True, high_open=True), "(0, 1)"),
        (ParamSpec("x", "float", 1.0, "d", 0.0, None), "[0, inf)"),
        (ParamSpec("x", "float", 1.0, "d", None, 2.5), "(-inf, 2.5]"),
        (ParamSpec("x", "int", 1, "d", 1, 1000), "[1, 1000]"),
        (ParamSpec("x", "float", 1.0, "d"), "any float"),
        (ParamSpec("x", "str", "a", "d", choices=("a", "b")), "one of 'a', 'b'"),
    ],
)
def test_range_text(spec: ParamSpec, text: str) -> None:
    assert spec.range_text() == text


def test_int_accepted_for_float_and_range_checked() -> None:
    spec = ParamSpec("gains.mu", "float", 0.9, "mu", 0.0, 1.0, low_open=True, high_open=True)
    with pytest.raises(ConfigError, match=r"s: gains\.mu must be in \(0, 1\), got 1"):
        spec.validate(1, "s")
    value = ParamSpec("x", "float", 1.0, "d", 0.0, None).validate(3, "s")
    assert value == 3.0 and isinstance(value, float)


def test_fixed_length_array() -> None:
    spec = ParamSpec("v", "float[]", [0.0, 0.0], "d", length=2)
    with pytest.raises(ConfigError, match=r"s: v must have 2 elements, got 3"):
        spec.validate([1.0, 2.0, 3.0], "s")


def test_bool_kind() -> None:
    spec = ParamSpec("flag", "bool", True, "d")
    assert spec.validate(False, "s") is False
    with pytest.raises(ConfigError, match=r"s: flag must be true or false, got 1"):
        spec.validate(1, "s")


def test_string_kind() -> None:
    spec = ParamSpec("name", "str", "", "d")
    with pytest.raises(ConfigError, match=r"s: name must be a string \(quote it in YAML\), got 3"):
        spec.validate(3, "s")


def test_unknown_key_lists_the_known_ones() -> None:
    known = (r"\(known: discovery, domain_id, floor.duration_s, floor.max_late_fraction, floor.max_stall_fraction, "
             r"startup_timeout_s, static_peers\)")
    with pytest.raises(ConfigError, match=r"etilc_launcher: unknown key 'domain' " + known):
        validate_section("etilc_launcher", {"domain": 3})


def test_int_range() -> None:
    with pytest.raises(ConfigError, match=r"etilc_launcher: domain_id must be in \[0, 232\], got 300"):
        validate_section("etilc_launcher", {"domain_id": 300})


# -- conversions: what ROS hands over is converted to the declared type ----------------------
def test_integers_in_a_float_list_are_floats() -> None:
    spec = ParamSpec("v", "float[]", [0.0, 0.0], "d")
    value = spec.validate([1, 0.8], "s")
    assert value == [1.0, 0.8] and [type(x) for x in value] == [float, float]


def test_array_types_of_rclpy_and_numpy_are_lists() -> None:
    """`ros2 param set /etilc_sim reset.q_rad "[1.0, 0.8]"` reaches the node as array('d', ...)."""
    spec = next(s for s in TABLES["etilc_sim"] if s.name == "reset.q_rad")
    for given in (array.array("d", [1.0, 0.8]), array.array("q", [1, 0]), np.array([1.0, 0.8]), (1.0, 0.8)):
        value = spec.validate(given, "etilc_sim")
        assert type(value) is list and all(type(x) is float for x in value)
        assert value == [float(x) for x in given]
    names = next(s for s in TABLES["/**"] if s.name == "joint_names")
    assert names.validate(["a", "b"], "/**") == ["a", "b"]


def test_a_string_is_never_a_list_or_a_number() -> None:
    vector = ParamSpec("v", "float[]", [0.0], "d")
    with pytest.raises(ConfigError, match=r"^s: v must be a list of float, got the string '1\.0, 0\.8'$"):
        vector.validate("1.0, 0.8", "s")
    number = ParamSpec("x", "float", 1.0, "d", 0.0, None)
    with pytest.raises(ConfigError, match=r"^s: x must be a number in \[0, inf\), got the string '1e-3'$"):
        number.validate("1e-3", "s")


def test_an_empty_list_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"^s: v must be a non-empty list of float"):
        ParamSpec("v", "float[]", [0.0], "d").validate([], "s")


def test_a_number_is_never_a_string() -> None:
    spec = next(s for s in TABLES["etilc_controller"] if s.name == "checkpoint_dir")
    with pytest.raises(ConfigError) as err:
        spec.validate(5, "etilc_controller")
    assert str(err.value) == "etilc_controller: checkpoint_dir must be a string (quote it in YAML), got 5"


# -- the nodes' side: declare_table on a real rclpy node --------------------------------------
@contextlib.contextmanager
def ros_node(name: str, params_file: Path | None = None) -> Iterator[object]:
    """An rclpy node in its own context (no executor, no other process), given `params_file`."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    args = ["--ros-args", "--params-file", str(params_file)] if params_file is not None else []
    context = Context()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(args=["test", *args], context=context, domain_id=domains.claim(100, 200))
    node = Node(name, context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def params_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_declare_table_converts_what_rcl_read_from_a_file(tmp_path: Path) -> None:
    """rcl reads `period_s: 2` as an integer and `[1, 2]` as an integer list: rclpy alone would refuse both."""
    from etilc_ros.nodes.common import declare_table
    from etilc_ros.params import SHARED, SHARED_PARAMS, SIM, SIM_PARAMS

    text = ("/**:\n  ros__parameters:\n    trial: {period_s: 2, dt_s: 1e-3}\n    robot: {link_lengths_m: [1, 2]}\n"
            "etilc_sim:\n  ros__parameters:\n    watchdog_timeout_s: 1\n    integrator: {substeps: 3}\n")
    with ros_node("etilc_sim", params_file(tmp_path, text)) as node:
        shared = declare_table(node, SHARED_PARAMS, SHARED)
        sim = declare_table(node, SIM_PARAMS, SIM)
        assert shared["trial.period_s"] == 2.0 and type(shared["trial.period_s"]) is float
        assert shared["trial.dt_s"] == 0.001
        assert shared["robot.link_lengths_m"] == [1.0, 2.0]
        assert sim["watchdog_timeout_s"] == 1.0 and sim["integrator.substeps"] == 3
        assert node.get_parameter("trial.period_s").value == 2.0  # declared as a double
        assert node.get_parameter("robot.link_lengths_m").type_.name == "DOUBLE_ARRAY"


def test_declare_table_refuses_a_number_for_a_string_in_one_line(tmp_path: Path) -> None:
    from etilc_ros.nodes.common import declare_table
    from etilc_ros.params import CONTROLLER, CONTROLLER_PARAMS

    text = "etilc_controller:\n  ros__parameters:\n    checkpoint_dir: 5\n"
    with ros_node("etilc_controller", params_file(tmp_path, text)) as node:
        with pytest.raises(ConfigError) as err:
            declare_table(node, CONTROLLER_PARAMS, CONTROLLER)
    assert str(err.value) == "etilc_controller: checkpoint_dir must be a string (quote it in YAML), got 5"


def test_run_time_sets_take_what_rclpy_passes() -> None:
    """What the parameter service hands the node for `ros2 param set ... "[1.0, 0.8]"` (array('d')), an
    integer list for a float list, and a refused value with the table's message as the reason."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rclpy.parameter import Parameter

    from etilc_ros.nodes.common import declare_table
    from etilc_ros.params import SIM, SIM_PARAMS

    def from_service(name: str, **value: object) -> Parameter:
        return Parameter.from_parameter_msg(ParameterMsg(name=name, value=ParameterValue(**value)))

    with ros_node("etilc_sim") as node:
        declare_table(node, SIM_PARAMS, SIM)
        given = from_service("reset.q_rad", type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.25, 0.5])
        assert isinstance(given.value, array.array)  # as rclpy gives it
        assert node.set_parameters([given])[0].successful
        assert list(node.get_parameter("reset.q_rad").value) == [1.25, 0.5]
        ints = from_service("reset.dq_radps", type=ParameterType.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, 0])
        assert node.set_parameters([ints])[0].successful
        assert node.get_parameter("reset.dq_radps").type_ == Parameter.Type.DOUBLE_ARRAY
        assert list(node.get_parameter("reset.dq_radps").value) == [1.0, 0.0]
        bad = node.set_parameters([Parameter("reset.mode", value="sideways")])[0]
        assert not bad.successful
        assert bad.reason == "etilc_sim: reset.mode must be one of 'random', 'given', got 'sideways'"
        text = node.set_parameters([Parameter("reset.q_rad", value="1.0, 0.8")])[0]
        assert not text.successful and "DOUBLE_ARRAY" in text.reason  # rclpy checks the type first
        assert list(node.get_parameter("reset.q_rad").value) == [1.25, 0.5]  # unchanged


def test_an_empty_list_where_it_means_unset() -> None:
    spec = next(s for s in TABLES["/**"] if s.name == "limits.effort_nm")
    assert spec.default == [] and spec.validate([], "/**") == []


def test_every_default_is_a_value_and_each_left_open_says_what_decides() -> None:
    """No parameter is declared without a value; `[]` and `auto` say in `unset` what they leave to."""
    open_ended = {}
    for table in TABLES.values():
        for spec in table:
            assert spec.default is not None, spec.name
            if spec.default == [] or (spec.kind == "str" and spec.default == "auto") or spec.name == "abort.max_tau_nm":
                assert spec.unset, spec.name
                open_ended[spec.name] = spec.default
            else:
                assert not spec.unset, spec.name
    assert open_ended == {"command.reliable": "auto", "arm.home_q_rad": [], "limits.effort_nm": [], "limits.position_rad": [],
                          "static_peers": [], "arm.idle": "auto", "theta0": "auto",
                          "abort.max_tau_nm": 0.0}  # 0: from the effort limits


def test_a_word_switch_takes_yaml_booleans_as_its_words() -> None:
    spec = next(s for s in TABLES["/**"] if s.name == "command.reliable")
    assert [spec.validate(v, "/**") for v in (True, False, "auto", "true")] == ["true", "false", "auto", "true"]
    with pytest.raises(ConfigError, match=r"^/\*\*: command.reliable must be a string \(quote it in YAML\), got 1$"):
        spec.validate(1, "/**")
    plain = next(s for s in TABLES["etilc_controller"] if s.name == "checkpoint_dir")
    with pytest.raises(ConfigError, match="must be a string"):
        plain.validate(True, "etilc_controller")  # other strings take no boolean


def test_table_default_is_the_tables_value_as_a_dataclass_holds_it() -> None:
    from etilc_ros.params import table_default

    assert table_default("qfiltered.cutoff_hz") == 3.0
    assert table_default("reference.amplitude_rad") == (0.8, 0.5)
    assert table_default("limits.effort_nm") == ()
    with pytest.raises(KeyError):
        table_default("no.such.key")


def all_values(node) -> dict[str, tuple[str, object]]:  # type: ignore[no-untyped-def]
    """Every declared parameter in one get_parameters call, as the parameter service answers it."""
    names = sorted(node._parameters)
    return {p.name: (p.type_.name, p.value if not hasattr(p.value, "tolist") else p.value.tolist())
            for p in node.get_parameters(names)}


def test_every_parameter_is_declared_with_a_value_of_its_type() -> None:
    from etilc_ros.nodes.common import declare_table
    from etilc_ros.params import CONTROLLER, CONTROLLER_PARAMS, SHARED, SHARED_PARAMS

    with ros_node("etilc_controller") as node:
        declare_table(node, SHARED_PARAMS, SHARED)
        declare_table(node, CONTROLLER_PARAMS, CONTROLLER)
        values = all_values(node)  # rclpy raises for a parameter without a value
        assert values["command.reliable"] == ("STRING", "auto")
        assert values["limits.effort_nm"] == ("DOUBLE_ARRAY", [])
        assert values["arm.home_q_rad"] == ("DOUBLE_ARRAY", [])
        assert node.describe_parameter("limits.effort_nm").read_only
        assert "NOT_SET" not in {kind for kind, _ in values.values()}


def test_a_parameter_file_and_command_line_overrides_set_the_open_ended_ones(tmp_path: Path) -> None:
    """`reliable: true` (a YAML boolean), `[]` (rcl gives it no type) and `-p key:=value` all declare."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from etilc_ros.nodes.common import declare_table
    from etilc_ros.params import SHARED, SHARED_PARAMS

    text = "/**:\n  ros__parameters:\n    command: {reliable: true}\n    arm: {home_q_rad: []}\n"
    context = Context()
    rclpy.init(args=["test", "--ros-args", "--params-file", str(params_file(tmp_path, text)),
                     "-p", "limits.effort_nm:=[60.0,30.0]"], context=context, domain_id=domains.claim(100, 200))
    try:
        node = Node("etilc_sim", context=context)
        values = declare_table(node, SHARED_PARAMS, SHARED)
        assert (values["command.reliable"], values["arm.home_q_rad"], values["limits.effort_nm"]) == ("true", [], [60.0, 30.0])
        got = all_values(node)
        assert got["command.reliable"] == ("STRING", "true") and got["arm.home_q_rad"] == ("DOUBLE_ARRAY", [])
        assert got["limits.effort_nm"] == ("DOUBLE_ARRAY", [60.0, 30.0])
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    context = Context()
    rclpy.init(args=["test", "--ros-args", "-p", "command.reliable:=false"], context=context,
               domain_id=domains.claim(100, 200))
    try:
        node = Node("etilc_sim", context=context)
        assert declare_table(node, SHARED_PARAMS, SHARED)["command.reliable"] == "false"
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
