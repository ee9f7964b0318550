"""A motion of your own (`reference.file`): read, resampled by a C2 spline, and refused before anything moves."""

from __future__ import annotations

import array
import json
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import yaml

from etilc_ros.cli import EXIT_ERROR, main
from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import CosineReference, SplineReference
from etilc_ros.motion import motion_file, motion_torques, read_motion, resolve_motion_path
from etilc_ros.params import ConfigError
from etilc_sim.model import inverse_dynamics

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "config" / "paper.yaml"
PANDA = REPO / "config" / "panda.yaml"
TWO_LINK_PICK = REPO / "config" / "two_link_pick.yaml"
PANDA_PICK = REPO / "config" / "panda_pick.yaml"
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


# -- the YAML `ros2 topic echo --once` prints --------------------------------------------------
class _EchoDumper(yaml.SafeDumper):
    """rosidl_runtime_py.convert.message_to_yaml's dump: an OrderedDict as a plain mapping in field order."""


_EchoDumper.add_representer(OrderedDict, lambda dumper, data: yaml.nodes.MappingNode(
    "tag:yaml.org,2002:map", [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]))


def _converted(value: object) -> object:
    if isinstance(value, (array.array, np.ndarray)):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_converted(v) for v in value]
    if hasattr(value, "get_fields_and_field_types"):
        return _message_dict(value)
    return value


def _message_dict(message: object) -> OrderedDict[str, object]:
    return OrderedDict((name, _converted(getattr(message, name))) for name in message.get_fields_and_field_types())


def echo_once(message: object) -> str:
    """What `ros2 topic echo --once` prints for `message`: rosidl_runtime_py's `message_to_yaml`
    (block style, fields in the message's order, arrays as lists) and the `---` after it."""
    return yaml.dump(_message_dict(message), Dumper=_EchoDumper, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=False) + "---\n"


def joint_trajectory(names: list[str], points: list[tuple[float, list[float], list[float], list[float]]]) -> object:
    trajectory_msgs = pytest.importorskip("trajectory_msgs.msg")
    from builtin_interfaces.msg import Duration

    message = trajectory_msgs.JointTrajectory(joint_names=names)
    for t, q, dq, ddq in points:
        sec = int(t)
        message.points.append(trajectory_msgs.JointTrajectoryPoint(
            positions=q, velocities=dq, accelerations=ddq,
            time_from_start=Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)))))
    return message


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def overlay(tmp_path: Path, motion: str, period_s: float, extra: str = "") -> Path:
    """A parameter file beside the motion that learns it (`reference.file` relative to it)."""
    return write(tmp_path, "overlay.yaml", f"/**:\n  ros__parameters:\n    trial: {{period_s: {period_s}}}\n"
                                           f"    reference: {{file: {motion}}}\n{extra}")


def refusal(paths: list[Path]) -> str:
    """The one line `load_config` refuses the motion with."""
    with pytest.raises(ConfigError) as info:
        load_config(paths)
    message = str(info.value)
    assert "\n" not in message
    return message


# -- reading ---------------------------------------------------------------------------------
def test_an_echoed_joint_trajectory_is_learned_unchanged(tmp_path: Path) -> None:
    """The points of a JointTrajectory as `ros2 topic echo --once` prints it, joints in another order
    than joint_names: the spline passes through every position, velocity and acceleration given."""
    q = [[0.2, 1.0], [0.5, 0.7], [0.1, 0.9], [0.3, 1.1]]  # the file's order: joint2, joint1
    dq = [[0.0, 0.0], [], [0.4, -0.2], [0.0, 0.0]]
    ddq = [[0.0, 0.0], [], [], [0.0, 0.0]]
    times = [0.0, 0.75, 1.5, 2.0]
    message = joint_trajectory(["joint2", "joint1"], list(zip(times, q, dq, ddq)))
    motion = write(tmp_path, "pick.yaml", echo_once(message))
    assert motion.read_text().startswith("header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: ''\njoint_names:\n")
    config = load_config([PAPER, overlay(tmp_path, "pick.yaml", 2.0)])
    reference = config.shared.reference
    assert isinstance(reference, SplineReference)
    t, knots = reference.knots
    np.testing.assert_array_equal(t, times)
    np.testing.assert_array_equal(knots, np.array(q)[:, ::-1])  # bit for bit, in joint_names' order
    q_d, dq_d, ddq_d = reference.sample(t)
    np.testing.assert_allclose(q_d, knots, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dq_d[[0, 2, 3]], np.array([dq[0], dq[2], dq[3]])[:, ::-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddq_d[[0, 3]], 0.0, rtol=0, atol=1e-12)
    for i, point in enumerate(t[1:-1], start=1):  # C2: q, dq, ddq continuous across every point
        left, right = reference.sample(np.array([point - 1e-7, point + 1e-7]))[2]
        assert np.max(np.abs(left - right)) < 1e-4, i
    assert reference.describe() == f"{tmp_path / 'pick.yaml'} (4 points, 2 s)"
    # the laws see it on the trial grid like the cosines: evaluate, position and sample agree
    for time in (0.0, 0.3, 1.2, 2.0):
        for a, b in zip(reference.evaluate(time), reference.sample(np.array([time]))):
            np.testing.assert_array_equal(a, b[0])
        assert reference.position_values(time) == reference.position(time).tolist()


def test_a_csv_motion_without_velocities_starts_and_ends_at_rest(tmp_path: Path) -> None:
    write(tmp_path, "m.csv", "# comment\nt,joint1,joint2\n0,1.0,0.8\n1.0,0.4,1.3\n2.5,-0.3,0.6\n4,1.0,0.8\n")
    reference = load_config([PAPER, overlay(tmp_path, "m.csv", 4.0)]).shared.reference
    t, q = reference.knots
    np.testing.assert_array_equal(q, [[1.0, 0.8], [0.4, 1.3], [-0.3, 0.6], [1.0, 0.8]])
    _, dq_d, _ = reference.sample(np.array([0.0, 4.0]))
    np.testing.assert_allclose(dq_d, 0.0, rtol=0, atol=1e-12)
    for point in t[1:-1]:
        left, right = reference.sample(np.array([point - 1e-7, point + 1e-7]))[2]
        assert np.max(np.abs(left - right)) < 1e-4


def test_the_cosine_reference_has_no_knots() -> None:
    reference = load_config([PAPER]).shared.reference
    assert isinstance(reference, CosineReference) and reference.knots is None
    assert reference.describe().startswith("cosine")


def test_the_startup_line_names_the_motion(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["offline", "--config", str(PAPER), "--config", str(TWO_LINK_PICK), "--iterations", "1"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == (f"etilc offline: law etilc, 1 iterations, seed 0, dt 0.001 s, "
                     f"motion {REPO / 'config' / 'motions' / 'two_link_pick.csv'} (5 points, 4 s)")


@pytest.mark.parametrize(("text", "expected"), [
    ("t,joint1,joint2,joint3\n0,0,0,0\n1,0,0,0\n",
     "joint joint3 not in joint_names ['joint1', 'joint2']"),
    ("t,joint1\n0,0\n1,0\n", "no positions for joint joint2 of joint_names"),
    ("t,joint1,joint1\n0,0,0\n1,0,0\n", "joint joint1 given twice"),
    ("time,joint1,joint2\n0,0,0\n1,0,0\n", "the header must be t,<joint names>, got time,joint1,joint2"),
    ("t,joint1,joint2\n0,0,0\n1,0\n", "row 3 has 2 values for the 3 columns of the header"),
    ("t,joint1,joint2\n0,0,x\n1,0,0\n", "row 2 is not numbers: 0,0,x"),
    ("t,joint1,joint2\n0,0,0\n", "a motion needs at least 2 points, got 1"),
])
def test_a_bad_csv_is_one_line(tmp_path: Path, text: str, expected: str) -> None:
    write(tmp_path, "m.csv", text)
    message = refusal([PAPER, overlay(tmp_path, "m.csv", 1.0)])
    assert message == f"/**: reference.file {tmp_path / 'm.csv'}: {expected}"


def test_a_bad_echo_yaml_is_one_line(tmp_path: Path) -> None:
    message = joint_trajectory(["joint1", "joint2"], [(0.0, [0.0, 0.0], [], []), (1.0, [0.1, 0.1], [], [])])
    write(tmp_path, "two.yaml", echo_once(message) + echo_once(message))
    assert refusal([PAPER, overlay(tmp_path, "two.yaml", 1.0)]).endswith(
        "holds more than one message; save one with ros2 topic echo --once")
    write(tmp_path, "short.yaml", echo_once(message).replace("  - 0.1\n  - 0.1\n", "  - 0.1\n", 1))
    assert refusal([PAPER, overlay(tmp_path, "short.yaml", 1.0)]).endswith(
        "point 1: positions has 1 values for 2 joint_names")
    write(tmp_path, "other.yaml", "data: 1.0\n---\n")
    assert "expected a trajectory_msgs/msg/JointTrajectory" in refusal([PAPER, overlay(tmp_path, "other.yaml", 1.0)])
    assert refusal([PAPER, overlay(tmp_path, "missing.yaml", 1.0)]).endswith("cannot read it (No such file or directory)")


def test_a_relative_path_is_taken_from_the_config_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "motions").mkdir()
    write(tmp_path / "motions", "m.csv", "t,joint1,joint2\n0,1,0.8\n2,0.5,0.5\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    config = load_config([PAPER, overlay(tmp_path, "motions/m.csv", 2.0)])
    assert config.raw["/**"]["reference.file"] == str(tmp_path / "motions" / "m.csv")  # what the nodes are given
    assert config.shared.reference.describe().startswith(str(tmp_path / "motions" / "m.csv"))


def test_a_package_that_is_not_there_is_named(tmp_path: Path) -> None:
    assert "no_such_package" in refusal([PAPER, overlay(tmp_path, "package://no_such_package/m.csv", 1.0)])


def test_a_period_other_than_the_motions_length_is_refused(tmp_path: Path) -> None:
    write(tmp_path, "m.csv", "t,joint1,joint2\n0,1,0.8\n2,0.5,0.5\n")
    message = refusal([PAPER, overlay(tmp_path, "m.csv", 3.0)])
    assert message == (f"/**: reference.file {tmp_path / 'm.csv'} ends at t = 2 s but trial.period_s is 3: set "
                       "trial.period_s: 2 (a trial runs the motion once, from its first point to its last)")


# -- the checks before anything moves ----------------------------------------------------------
@pytest.mark.parametrize(("rows", "expected"), [
    ("0,1,0.8\n1,0.5,0.5\n1,0.4,0.4\n", "times must increase strictly: point 2 at t = 1 s is not after point 1 at 1 s"),
    ("0,1,0.8\n2,0.5,0.5\n1,0.4,0.4\n", "times must increase strictly: point 2 at t = 1 s is not after point 1 at 2 s"),
    ("0,1,0.8\nnan,0.5,0.5\n2,0.4,0.4\n", "point 1 has time nan, not finite"),
    ("0,1,0.8\n1,0.5,0.5\ninf,0.4,0.4\n", "point 2 has time inf, not finite"),
    ("0.5,1,0.8\n2,0.5,0.5\n", "the motion must start at t = 0 (q_d(0) is its first point), its first point is at t = 0.5 s"),
    ("0,1,0.8\n1,0.5,nan\n2,0.4,0.4\n", "joint joint2 at t = 1 s has position nan, not finite"),
])
def test_times_and_positions_must_be_finite_and_times_increase(tmp_path: Path, rows: str, expected: str) -> None:
    write(tmp_path, "m.csv", "t,joint1,joint2\n" + rows)
    assert refusal([PAPER, overlay(tmp_path, "m.csv", 2.0)]) == f"/**: reference.file {tmp_path / 'm.csv'}: {expected}"


def test_a_position_past_the_urdf_limit_is_refused(tmp_path: Path) -> None:
    """Panda joint 4 lives in [-3.0718, -0.0698] rad: a motion through -0.02 rad is refused, naming it."""
    home = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    out = list(home)
    out[3] = -0.02
    header = "t," + ",".join(PANDA_JOINTS)
    write(tmp_path, "m.csv", "\n".join([header, "0," + ",".join(map(str, home)), "2," + ",".join(map(str, out)),
                                        "4," + ",".join(map(str, home))]) + "\n")
    message = refusal([PANDA, overlay(tmp_path, "m.csv", 4.0)])
    assert message == (f"/**: reference.file {tmp_path / 'm.csv'}: joint panda_joint4 at t = 2.000 s is at -0.02 rad, "
                       "outside its limits [-3.072, -0.0698] rad (the URDF)")


def test_limits_position_rad_bounds_the_papers_arm(tmp_path: Path) -> None:
    limits = "    limits:\n      position_rad: [-1.5, 1.5, -1.0, 1.2]\n"
    message = refusal([PAPER, TWO_LINK_PICK, write(tmp_path, "l.yaml", "/**:\n  ros__parameters:\n" + limits)])
    assert message.startswith(f"/**: reference.file {REPO / 'config' / 'motions' / 'two_link_pick.csv'}: joint joint2 at t = ")
    assert message.endswith("rad, outside its limits [-1, 1.2] rad (limits.position_rad)")
    value = float(message.split(" is at ")[1].split(" rad")[0])
    assert value > 1.2
    for bad, expected in (("[-1.5, 1.5]", "limits.position_rad must have 4 elements"),
                          ("[-1.5, 1.5, 1.0, -1.0]", "limits.position_rad of joint joint2 must be lower < upper")):
        text = f"/**:\n  ros__parameters:\n    limits:\n      position_rad: {bad}\n"
        assert expected in refusal([PAPER, TWO_LINK_PICK, write(tmp_path, "l.yaml", text)])


def test_a_velocity_past_the_urdf_limit_is_refused(tmp_path: Path) -> None:
    """Panda joint 1 may turn at 2.175 rad/s: 2 rad and back in 2 s through a cubic spline is too fast."""
    header = "t," + ",".join(PANDA_JOINTS)
    home = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    far = [2.0, *home[1:]]
    write(tmp_path, "m.csv", "\n".join([header, "0," + ",".join(map(str, home)), "1," + ",".join(map(str, far)),
                                        "2," + ",".join(map(str, home))]) + "\n")
    message = refusal([PANDA, overlay(tmp_path, "m.csv", 2.0)])
    assert message.startswith(f"/**: reference.file {tmp_path / 'm.csv'}: joint panda_joint1 at t = ")
    assert message.endswith("rad/s, above its velocity limit 2.175 rad/s (the URDF)")
    speed = float(message.split(" moves at ")[1].split(" rad/s")[0])
    assert abs(speed) > 2.175


def _peak_torques(paths: list[Path]) -> np.ndarray:
    config = load_config(paths)
    times = config.shared.grid.times()
    return np.max(np.abs(motion_torques(config.sim.arm, times, *config.shared.reference.sample(times))), axis=0)


def _past_effort(tmp_path: Path) -> tuple[Path, float]:
    """An overlay whose joint 2 effort limit the two-link pick motion exceeds by 10 % (with the margin)."""
    peak = _peak_torques([PAPER, TWO_LINK_PICK])
    limit = float(peak[1]) / (0.8 * 1.1)  # peak = 1.1 x margin x limit
    assert peak[0] < 0.8 * 80.0  # joint 1 inside
    return write(tmp_path, "effort.yaml", f"/**:\n  ros__parameters:\n    limits:\n      effort_nm: [80.0, {limit!r}]\n"), limit


def test_a_torque_past_the_effort_margin_is_refused(tmp_path: Path) -> None:
    past, limit = _past_effort(tmp_path)
    message = refusal([PAPER, TWO_LINK_PICK, past])
    assert message.startswith(f"/**: reference.file {REPO / 'config' / 'motions' / 'two_link_pick.csv'}: joint joint2 at t = ")
    assert message.endswith(f"(inverse dynamics, nominal payload), beyond limits.effort_margin 0.8 x limits.effort_nm "
                            f"{limit:g} = {0.8 * limit:.4g} N m")
    needed = float(message.split(" needs ")[1].split(" N m")[0])
    assert abs(needed) == pytest.approx(1.1 * 0.8 * limit, rel=1e-3)
    # a margin of 0.9 lets the same motion through (1.1 x 0.8 = 0.88 < 0.9)
    wider = write(tmp_path, "margin.yaml", "/**:\n  ros__parameters:\n    limits: {effort_margin: 0.9}\n")
    load_config([PAPER, TWO_LINK_PICK, past, wider])


@pytest.mark.parametrize("margin", ["0.0", "1.5", "-0.1"])
def test_the_effort_margin_is_validated(tmp_path: Path, margin: str) -> None:
    bad = write(tmp_path, "m.yaml", f"/**:\n  ros__parameters:\n    limits: {{effort_margin: {margin}}}\n")
    assert refusal([PAPER, bad]) == f"/**: limits.effort_margin must be in (0, 1], got {float(margin)!r}"


def test_the_panda_pick_torque_is_pinocchios_rnea(tmp_path: Path) -> None:
    """The chain's torque along the motion is RNEA with the payload at t and its rate (F dq): it equals
    M ddq + (C + F) dq + G of the arm's own numpy dynamics (an independent reference)."""
    config = load_config([PANDA, PANDA_PICK])
    arm = config.sim.arm
    times = np.array([0.0, 0.7, 1.9, 3.3, 4.0])
    q, dq, ddq = config.shared.reference.sample(times)
    tau = motion_torques(arm, times, q, dq, ddq)
    for i, t in enumerate(times):
        np.testing.assert_allclose(tau[i], inverse_dynamics(arm, float(t), q[i], dq[i], ddq[i]), rtol=1e-9, atol=1e-9)
    peak = _peak_torques([PANDA, PANDA_PICK])
    limits = np.array(config.shared.limits.effort_nm)
    assert np.all(peak <= 0.8 * limits)  # the shipped motion passes the check


def test_a_refused_motion_starts_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """offline, launch and sweep refuse the motion 10 % past its effort limit with the same one line, before
    anything runs: no table, no launch line, no process, no sweep output."""
    for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS"):
        monkeypatch.setenv(name, "")
    monkeypatch.setenv("ETILC_LOCK_DIR", str(tmp_path / "locks"))
    past, _ = _past_effort(tmp_path)
    expected = refusal([PAPER, TWO_LINK_PICK, past])
    configs = ["--config", str(PAPER), "--config", str(TWO_LINK_PICK), "--config", str(past)]
    summary = tmp_path / "launch.json"
    for argv in (["offline", *configs, "--iterations", "1"],
                 ["launch", *configs, "--iterations", "1", "--mode", "lockstep", "--json", str(summary)],
                 ["sweep", *configs, "--seeds", "0-1", "--iterations", "1", "--json", str(tmp_path / "sweep.json")]):
        assert main(argv) == EXIT_ERROR
        captured = capsys.readouterr()
        assert captured.err.strip().splitlines() == [f"ERROR: {expected}"], argv
        assert "etilc offline: law" not in captured.out and "etilc launch: law" not in captured.out
        assert "etilc sweep:" not in captured.out
    data = json.loads(summary.read_text(encoding="utf-8"))
    assert data["status"] == "failed" and data["iterations"] == [] and data["reason"] == expected
    assert not (tmp_path / "sweep.json").exists()
    assert not (tmp_path / "locks").exists() or not any((tmp_path / "locks").iterdir())


def test_read_motion_orders_joints_by_name(tmp_path: Path) -> None:
    path = write(tmp_path, "m.csv", "t,b,a,c\n0,2,1,3\n1,5,4,6\n")
    t, q = read_motion(str(path), ["a", "b", "c"]).knots
    np.testing.assert_array_equal(t, [0.0, 1.0])
    np.testing.assert_array_equal(q, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert not q.flags.writeable


def test_package_etilc_sim_names_etilc_sims_directory(tmp_path: Path) -> None:
    assert motion_file("package://etilc_sim/data/panda.urdf") == REPO / "etilc_sim" / "data" / "panda.urdf"
    assert resolve_motion_path("package://etilc_sim/m.csv", tmp_path) == "package://etilc_sim/m.csv"  # kept as given
    message = refusal([PAPER, overlay(tmp_path, "package://etilc_sim/data/no_motion.csv", 1.0)])
    assert message == "/**: reference.file package://etilc_sim/data/no_motion.csv: cannot read it (No such file or directory)"


def test_the_sweep_line_names_the_motion(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "--config", str(PAPER), "--config", str(TWO_LINK_PICK), "--seeds", "0-1", "--iterations", "1",
                 "--json", str(tmp_path / "sweep.json")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.endswith(f", motion {REPO / 'config' / 'motions' / 'two_link_pick.csv'} (5 points, 4 s)")
    single = load_config([PAPER, TWO_LINK_PICK])
    runs = json.loads((tmp_path / "sweep.json").read_text(encoding="utf-8"))["runs"]
    for run in runs:  # each trial of the sweep is the single run on the same motion
        assert run["J"][0] == pytest.approx(OfflineExperiment(single, seed=run["seed"]).run_iteration().j, rel=0, abs=1e-9)
