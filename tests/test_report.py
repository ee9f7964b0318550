"""`etilc report`: figures and the J_k summary from bags (offline-made bags, and one recorded)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from etilc_msgs_py import names
from etilc_ros.laws.reference_points import ReferencePoints, reference_points
from etilc_ros.recording import SplitBagWriter, jazzy_typestore
from etilc_ros.recording.synthetic import Sample, iteration_samples, report_values
from etilc_ros.report import ReportError, read_bag, write_report

REPO = Path(__file__).resolve().parents[1]
TS = jazzy_typestore()
JS = "sensor_msgs/msg/JointState"
DS = "diagnostic_msgs/msg/DiagnosticStatus"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JOINTS = ("joint1", "joint2")
PER_BAG = ("positions", "velocities", "errors", "z", "torques", "J")


def _time(ns: int) -> object:
    sec, nsec = divmod(ns, 1_000_000_000)
    return TS.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def _js(stamp: int, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray, joints=JOINTS) -> bytes:
    T = TS.types
    msg = T[JS](header=T["std_msgs/msg/Header"](stamp=_time(stamp), frame_id=""), name=list(joints),
                position=np.asarray(position, float), velocity=np.asarray(velocity, float),
                effort=np.asarray(effort, float))
    return bytes(TS.serialize_cdr(msg, JS))


def _trajectory(points: ReferencePoints) -> bytes:
    """/etilc/reference as the trial manager publishes it (`etilc_msgs_py.convert.joint_trajectory`),
    serialized as DDS delivers it (rclpy's `serialize_message` pads this type past its end)."""
    T = TS.types
    point = T["trajectory_msgs/msg/JointTrajectoryPoint"]
    duration = T["builtin_interfaces/msg/Duration"]
    msg = T[names.JOINT_TRAJECTORY_TYPE](
        header=T["std_msgs/msg/Header"](stamp=_time(0), frame_id=""), joint_names=list(JOINTS),
        points=[point(positions=points.q[i], velocities=points.dq[i], accelerations=points.ddq[i],
                      effort=np.zeros(0), time_from_start=duration(*divmod(int(round(t * 1e9)), 1_000_000_000)))
                for i, t in enumerate(points.t.tolist())])
    return bytes(TS.serialize_cdr(msg, names.JOINT_TRAJECTORY_TYPE))


def _format(value: object) -> str:
    """As the trial manager writes values (etilc_msgs_py.convert.status): floats with repr."""
    return repr(value) if isinstance(value, float) else str(value)


def _status(message: str, values: dict[str, object]) -> bytes:
    T = TS.types
    msg = T[DS](level=0, name="etilc_trial_manager", message=message, hardware_id="",
                values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=_format(v)) for k, v in values.items()])
    return bytes(TS.serialize_cdr(msg, DS))


def make_bag(path: Path, law: str, iterations: int = 3, *, scale: float = 1.0, reports: bool = True,
             partial: bool = False, held_states: bool = True, swap_joints: bool = False,
             reference: ReferencePoints | None = None) -> list[dict[str, object]]:
    """A bag as the recorder writes it from the stack: states (plus held ones between
    iterations), stamped commands, one report per iteration; returns the report values.
    `reference`: first the trial manager's /etilc/reference of these points and a trial status
    saying what they are."""
    writer = SplitBagWriter(path, fsync=False)
    writer.open()
    writer.add_topic(names.JOINT_STATES, JS)
    writer.add_topic(names.EFFORT_COMMAND, JS)
    writer.add_topic(names.ITERATION_REPORT, DS)
    log = 10**18
    if reference is not None:
        writer.add_topic(names.REFERENCE, names.JOINT_TRAJECTORY_TYPE)
        writer.add_topic(names.TRIAL_STATUS, DS)
        writer.write(names.REFERENCE, log, _trajectory(reference))
        log += 1000
        writer.write(names.TRIAL_STATUS, log, _status("idle: call /etilc/start_trial", {
            "state": "idle", "k": -1, "reference_points": "knots" if reference.knots else "samples"}))
    values_out = []
    order = [1, 0] if swap_joints else [0, 1]
    joints = [JOINTS[i] for i in order]
    for k in range(iterations + (1 if partial else 0)):
        samples = iteration_samples(k, 500, 0.01)
        samples = [Sample(s.stamp_ns, s.q * 1.0, s.dq, s.tau * scale) for s in samples]
        if held_states:  # the arm held at the new initial state before the trial is released
            for _ in range(3):
                log += 1000
                writer.write(names.JOINT_STATES, log, _js(samples[0].stamp_ns - 10**7, samples[0].q[order],
                                                           samples[0].dq[order], np.zeros(2), joints))
        last = k == iterations
        for s in samples[: 250 if last else None]:
            log += 1000
            writer.write(names.JOINT_STATES, log, _js(s.stamp_ns, s.q[order], s.dq[order], s.tau[order], joints))
            log += 1000
            writer.write(names.EFFORT_COMMAND, log, _js(s.stamp_ns, [], [], s.tau[order], joints))
        if last:
            break
        values = report_values(k, samples, law)
        values["J"] = float(values["J"]) * scale  # distinct curves per law
        values_out.append(values)
        if reports:
            log += 10**6
            writer.write(names.ITERATION_REPORT, log, _status(f"iteration {k}: J={values['J']:.6g} rad", values))
        writer.split()
    writer.close()
    return values_out


def table_rows(summary: str, section: str) -> list[list[str]]:
    """The cells of the first table after `## section`."""
    lines = summary.splitlines()
    start = lines.index(f"## {section}")
    rows = []
    in_table = False
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        if line.startswith("|"):
            in_table = True
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not set(cells[0]) <= set("-:"):
                rows.append(cells)
        elif in_table:
            break
    return rows[1:]  # without the header


def assert_png(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 1000, path
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert float(np.ptp(image[..., :3])) > 0.1  # not blank


# -- reading and cutting ------------------------------------------------------------------
def test_iterations_are_the_commanded_states_cut_at_the_reports(tmp_path: Path) -> None:
    values = make_bag(tmp_path / "bag", "etilc", 3, partial=True, swap_joints=True)
    from etilc_ros.config import load_config

    config = load_config([REPO / "config" / "paper.yaml"])
    data = read_bag(tmp_path / "bag", config.shared.joint_names)
    assert data.law == "etilc"
    assert [it.k for it in data.complete] == [0, 1, 2]
    assert len(data.iterations) == 4 and not data.iterations[-1].complete  # the one in progress
    for it, want in zip(data.complete, values):
        samples = iteration_samples(it.k, 500, 0.01)
        np.testing.assert_allclose(it.t, np.arange(500) * 0.01, atol=1e-12)  # held states left out
        np.testing.assert_array_equal(it.q, np.array([s.q for s in samples]))  # joint order restored
        np.testing.assert_array_equal(it.tau, np.array([s.tau for s in samples]))
        assert math.isclose(it.j_from_states(config.shared.reference, config.shared.t_eps_s), float(want["J"]),
                            rel_tol=1e-9)
        assert it.report is not None and it.report["J"] == repr(float(want["J"]))


def test_without_reports_iterations_are_cut_at_stamp_gaps(tmp_path: Path) -> None:
    make_bag(tmp_path / "bag", "ptype", 3, reports=False, held_states=False)
    data = read_bag(tmp_path / "bag", JOINTS)
    assert data.law == "bag"  # no report: the bag's name
    assert [it.t.size for it in data.iterations] == [500, 500, 500]
    assert all(it.complete and it.report is None for it in data.iterations)


# -- figures and summary ------------------------------------------------------------------
def test_report_of_one_bag_writes_the_figures_and_the_j_table(tmp_path: Path) -> None:
    values = make_bag(tmp_path / "bag", "etilc", 3, partial=True)
    summary = write_report([tmp_path / "bag"], tmp_path / "out")
    assert summary == tmp_path / "out" / "summary.md"
    for what in PER_BAG:
        assert_png(tmp_path / "out" / f"etilc_{what}.png")
    assert not (tmp_path / "out" / "J_compare.png").exists()
    text = summary.read_text()
    rows = table_rows(text, "etilc")
    assert [r[0] for r in rows] == ["0", "1", "2"]
    assert [r[1] for r in rows] == [repr(float(v["J"])) for v in values]  # the reports' J, verbatim
    for r, v in zip(rows, values):
        assert math.isclose(float(r[2]), float(v["J"]), rel_tol=1e-5)  # recomputed from the states
        assert float(r[3]) == float(v["max_abs_tau"]) and r[4] == "500" and r[9] == "500 / 500"
    assert "+1 in progress" in text


def test_q_d_is_drawn_from_the_bags_reference_and_its_knots_marked(tmp_path: Path) -> None:
    """The motion the trial manager published (/etilc/reference) is the q_d of the figures and of
    "J from bag", whatever the config says; a file's points are marked on q_d."""
    from etilc_ros.config import load_config

    from tests.test_reference_points import SplineMotion

    config = load_config([REPO / "config" / "paper.yaml"])
    shared = config.shared
    cosine = reference_points(shared.reference, shared.grid)
    shifted = ReferencePoints(cosine.t, cosine.q + [0.05, 0.0], cosine.dq, cosine.ddq)  # not the config's q_d
    t = np.array([0.0, 1.2, 2.5, 5.0])
    knots = reference_points(SplineMotion(t, shared.reference.sample(t)[0] + [[0.0, 0.1]] * 4), shared.grid)
    reports = {}
    for name, points in (("plain", None), ("shifted", shifted), ("knots", knots)):
        reports[name] = make_bag(tmp_path / name, "etilc", 2, reference=points)
        summary = write_report([tmp_path / name], tmp_path / f"out_{name}", config=config).read_text()
        for what in PER_BAG:
            assert_png(tmp_path / f"out_{name}" / f"etilc_{what}.png")
        data = read_bag(tmp_path / name, JOINTS)
        if points is None:
            assert data.reference is None and "q_d: from the config (the bag has no /etilc/reference" in summary
            continue
        assert data.reference is not None and data.reference.knots == points.knots
        np.testing.assert_array_equal(data.reference.q, points.q)
        np.testing.assert_allclose(data.reference.t, points.t, rtol=0, atol=1e-9)
        it = data.complete[-1]
        rows = table_rows(summary, "etilc")
        j_bag = it.j_from_states(data.reference, shared.t_eps_s, shared.grid)
        assert float(rows[-1][2]) == pytest.approx(j_bag, rel=1e-5)  # "J from bag" against the bag's q_d
        assert j_bag != pytest.approx(it.j_from_states(shared.reference, shared.t_eps_s, shared.grid), rel=1e-3)
        if points.knots:
            assert "q_d: from the bag's /etilc/reference, 4 points of the motion's file (marked on q_d) over [0, 5] s." \
                in summary
        else:
            assert "q_d: from the bag's /etilc/reference, 501 samples of the reference over [0, 5] s." in summary
    # the marks are drawn: the knots' figure of positions differs from one of the same q_d without them
    unmarked = ReferencePoints(knots.t, knots.q, knots.dq, knots.ddq, knots=False)
    make_bag(tmp_path / "unmarked", "etilc", 2, reference=unmarked)
    write_report([tmp_path / "unmarked"], tmp_path / "out_unmarked", config=config)
    marked_png = imread(tmp_path / "out_knots" / "etilc_positions.png")
    unmarked_png = imread(tmp_path / "out_unmarked" / "etilc_positions.png")
    assert marked_png.shape == unmarked_png.shape and float(np.abs(marked_png - unmarked_png).max()) > 0.1


def test_report_of_three_laws_overlays_their_j_curves(tmp_path: Path) -> None:
    bags = []
    want = {}
    for law, scale in (("etilc", 1.0), ("ptype", 3.0), ("rectified", 0.5)):
        bags.append(tmp_path / law)
        want[law] = make_bag(bags[-1], law, 4, scale=scale)
    summary = write_report(bags, tmp_path / "out")
    assert_png(tmp_path / "out" / "J_compare.png")
    for law in want:
        for what in PER_BAG:
            assert_png(tmp_path / "out" / f"{law}_{what}.png")
        assert [r[1] for r in table_rows(summary.read_text(), law)] == [repr(float(v["J"])) for v in want[law]]
    rows = table_rows(summary.read_text(), "Comparison")
    assert len(rows) == 4
    for k, row in enumerate(rows):
        assert row[0] == str(k)
        for law, cell in zip(want, row[1:]):
            assert math.isclose(float(cell), float(want[law][k]["J"]), rel_tol=1e-5)


def test_two_bags_of_one_law_are_told_apart(tmp_path: Path) -> None:
    make_bag(tmp_path / "run1", "etilc", 2)
    make_bag(tmp_path / "run2", "etilc", 2)
    write_report([tmp_path / "run1", tmp_path / "run2"], tmp_path / "out")
    assert_png(tmp_path / "out" / "etilc_run1_J.png")
    assert_png(tmp_path / "out" / "etilc_run2_J.png")


# -- command line -------------------------------------------------------------------------
def main(argv: list[str]) -> int:
    """`etilc report ARGV...`"""
    from etilc_ros.cli import main as etilc

    return etilc(["report", *argv])


def test_the_command_line_has_the_report_subcommand(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from etilc_ros.cli import build_parser

    make_bag(tmp_path / "bag", "etilc", 2)
    args = build_parser().parse_args(["report", str(tmp_path / "bag"), "--out", str(tmp_path / "out"),
                                      "--config", str(REPO / "config" / "paper.yaml")])
    assert args.func(args) == 0
    assert f"summary: {tmp_path / 'out' / 'summary.md'}" in capsys.readouterr().out


@pytest.mark.parametrize("kind", ["missing", "not_a_bag", "broken_metadata", "no_states"])
def test_report_of_a_bad_bag_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    bag = tmp_path / "bag"
    if kind == "not_a_bag":
        bag.mkdir()
    elif kind == "broken_metadata":
        bag.mkdir()
        (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9, relative_file_paths: [x.mcap]")
    elif kind == "no_states":
        writer = SplitBagWriter(bag, fsync=False)
        writer.open()
        writer.add_topic(names.ITERATION_REPORT, DS)
        writer.write(names.ITERATION_REPORT, 1, _status("r", {"k": 0}))
        writer.close()
    assert main([str(bag), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("ERROR: ") and str(bag) in err
    with pytest.raises(ReportError):
        write_report([bag], tmp_path / "out2")


def test_report_with_a_bad_config_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make_bag(tmp_path / "bag", "etilc", 1)
    bad = tmp_path / "bad.yaml"
    bad.write_text("nonsense_section:\n  ros__parameters: {}\n")
    assert main([str(tmp_path / "bag"), "--out", str(tmp_path / "out"), "--config", str(bad)]) == 1
    assert capsys.readouterr().err.startswith("ERROR: ")


def test_etilc_report_from_the_main_command_line(tmp_path: Path) -> None:
    """`etilc report` and `python -m etilc_ros.report`, the same command."""
    make_bag(tmp_path / "bag", "etilc", 2)
    commands = [[sys.executable, "-m", "etilc_ros.report"], [sys.executable, "-m", "etilc_ros.cli", "report"]]
    for i, cmd in enumerate(commands):
        out = tmp_path / f"out{i}"
        result = subprocess.run([*cmd, str(tmp_path / "bag"), "--out", str(out)], cwd=REPO, capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 0, result.stderr
        assert f"summary: {out / 'summary.md'}" in result.stdout
        result = subprocess.run([*cmd, str(tmp_path / "nothing"), "--out", str(out)], cwd=REPO, capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 1 and "ERROR: " in result.stderr


# -- on a recorded bag --------------------------------------------------------------------
@pytest.mark.ros
def test_report_on_a_recorded_bag(tmp_path: Path) -> None:
    from tests.test_recording import Proc, ros_env, wait_for_parts

    env = ros_env()
    bag = tmp_path / "run"
    procs: list[Proc] = []
    try:
        rec = Proc([sys.executable, "-m", "etilc_ros.nodes.recorder", "--out", str(bag)], env)
        procs.append(rec)
        rec.wait_for_line("etilc_recorder: recording", 30.0)
        pub = Proc([sys.executable, "-m", "etilc_ros.recording.synthetic", "--iterations", "3", "--samples", "500",
                    "--dt", "0.01", "--law", "rectified"], env)
        procs.append(pub)
        assert pub.wait(60.0) == 0, pub.output
        wait_for_parts(bag, 3, 20.0)
        rec.signal(signal.SIGINT)
        assert rec.wait(30.0) == 0, rec.output
    finally:
        for p in procs:
            p.end()
    out = tmp_path / "report"
    result = subprocess.run([sys.executable, "-m", "etilc_ros.report", str(bag), "--out", str(out)], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert f"summary: {out / 'summary.md'}" in result.stdout
    for what in PER_BAG:
        assert_png(out / f"rectified_{what}.png")
    rows = table_rows((out / "summary.md").read_text(), "rectified")
    want = [report_values(k, iteration_samples(k, 500, 0.01), "rectified") for k in range(3)]
    assert [r[1] for r in rows] == [repr(float(v["J"])) for v in want]
    assert [r[9] for r in rows] == ["500 / 500"] * 3


# -- what the bag lost --------------------------------------------------------------------
def test_report_prints_the_states_and_commands_missing_per_iteration(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A bag whose recorder missed samples 100-149 (states and commands) of iteration 1 and three
    states of iteration 2: `etilc report` prints per iteration what is missing, from the bag against
    the controller's samples and from the recorder's own count (its part stats, sequence gaps)."""
    from etilc_ros.recording import BagRecorder
    from etilc_ros.recording.core import PART_STATS_TOPIC

    writer = SplitBagWriter(tmp_path / "bag", fsync=False)
    recorder = BagRecorder(writer, threaded=False)
    recorder.start()
    for topic, msgtype in ((names.JOINT_STATES, JS), (names.EFFORT_COMMAND, JS), (names.ITERATION_REPORT, DS)):
        recorder.declare(topic, msgtype, [])
    dropped = {1: {names.JOINT_STATES: range(100, 150), names.EFFORT_COMMAND: range(100, 150)},
               2: {names.JOINT_STATES: range(497, 500)}}  # the last three states: the gap shows in the next part
    log = 10**18
    gap = {names.JOINT_STATES: 0, names.EFFORT_COMMAND: 0}
    for k in range(3):
        samples = iteration_samples(k, 500, 0.01)
        for i, s in enumerate(samples):
            for topic, data in ((names.JOINT_STATES, _js(s.stamp_ns, s.q, s.dq, s.tau)),
                                (names.EFFORT_COMMAND, _js(s.stamp_ns, [], [], s.tau))):
                log += 1000
                if i in dropped.get(k, {}).get(topic, ()):
                    gap[topic] += 1
                    continue
                recorder.put_batch([(topic, log, data, gap[topic])])
                gap[topic] = 0
        log += 10**6
        recorder.put(names.ITERATION_REPORT, log, _status(f"iteration {k}", report_values(k, samples, "etilc")))
    log += 1000  # the held arm's next state reveals iteration 2's lost tail
    recorder.put_batch([(names.JOINT_STATES, log, _js(log, np.zeros(2), np.zeros(2), np.zeros(2)), gap[names.JOINT_STATES])])
    recorder.stop()
    parts = recorder.take_announced()
    assert [(p.part, p.report_ks) for p in parts] == [(0, (0,)), (1, (1,)), (2, (2,)), (3, ())]
    assert [p.missing(names.JOINT_STATES) for p in parts] == [0, 50, 0, 3]
    assert [p.missing(names.EFFORT_COMMAND) for p in parts] == [0, 50, 0, 0]
    assert parts[1].messages[names.JOINT_STATES] == 450

    data = read_bag(tmp_path / "bag", JOINTS)
    assert [(it.k, it.states_missing, it.commands_missing) for it in data.complete] == [(0, 0, 0), (1, 50, 50), (2, 3, 0)]
    assert data.recorder_lost(1, names.EFFORT_COMMAND) == 50 and data.recorder_lost(2, names.JOINT_STATES) == 0
    assert len(data.parts) == 4 and all(PART_STATS_TOPIC not in it.report for it in data.complete)  # type: ignore[operator]

    out = tmp_path / "report"
    assert main([str(tmp_path / "bag"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in printed.splitlines() if line.strip()[:1].isdigit()}
    # k, samples, states, commands, states missing, commands missing, recorder lost states/commands/clock
    assert rows["0"] == ["0", "500", "500", "500", "0", "0", "0/0/0"]
    assert rows["1"] == ["1", "500", "450", "450", "50", "50", "50/50/0"]
    assert rows["2"] == ["2", "500", "497", "500", "3", "0", "0/0/0"]  # its tail's gap showed in the next part
    summary = (out / "summary.md").read_text()
    assert "iteration 1: 50 states and 50 commands are not in the bag" in summary
    assert "Missing from the bag, per iteration:" in summary


def test_a_command_received_after_its_report_stays_in_its_iteration(tmp_path: Path) -> None:
    """DDS resent a lost command after the iteration's report had arrived: the report cuts by
    receive time, then gives the command back to the iteration its stamp belongs to."""
    writer = SplitBagWriter(tmp_path / "bag", fsync=False)
    writer.open()
    for topic, msgtype in ((names.JOINT_STATES, JS), (names.EFFORT_COMMAND, JS), (names.ITERATION_REPORT, DS)):
        writer.add_topic(topic, msgtype)
    log, late = 10**18, None
    for k in range(2):
        samples = iteration_samples(k, 200, 0.01)
        for i, s in enumerate(samples):
            log += 1000
            writer.write(names.JOINT_STATES, log, _js(s.stamp_ns, s.q, s.dq, s.tau))
            if k == 0 and i == 150:
                late = _js(s.stamp_ns, [], [], s.tau)  # arrives after report 0
                continue
            log += 1000
            writer.write(names.EFFORT_COMMAND, log, _js(s.stamp_ns, [], [], s.tau))
        log += 10**6
        values = {**report_values(k, samples, "etilc"), "stamp0_ns": samples[0].stamp_ns}
        writer.write(names.ITERATION_REPORT, log, _status(f"iteration {k}", values))
        if k == 0:
            log += 1000
            writer.write(names.EFFORT_COMMAND, log, late)  # type: ignore[arg-type]
    writer.close()
    data = read_bag(tmp_path / "bag", JOINTS)
    assert [(it.k, it.t_cmd.size, it.commands_missing) for it in data.complete] == [(0, 200, 0), (1, 200, 0)]


def test_a_bag_of_other_joints_names_them_and_asks_for_the_runs_config(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A Panda bag reported with the default (two-link) config: the error names both sets of joints."""
    bag = tmp_path / "bag"
    writer = SplitBagWriter(bag, fsync=False)
    writer.open()
    writer.add_topic(names.JOINT_STATES, JS)
    writer.write(names.JOINT_STATES, 1, _js(1, [0.1, 0.2], [0.0, 0.0], [0.0, 0.0], joints=("shoulder", "elbow")))
    writer.close()
    assert main([str(bag), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "of the joints shoulder, elbow, none with all of the config's joint_names (joint1, joint2)" in err
    assert "--config" in err
