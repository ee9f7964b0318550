"""The recorder: split bag writer, split rule, and the node against a synthetic publisher.

The ROS tests start the recorder (`python -m etilc_ros.nodes.recorder`) and the synthetic
stack stand-in (`python -m etilc_ros.recording.synthetic`) as processes in a private domain
(ROS_DOMAIN_ID in 100..199, discovery on localhost), and end each by PID.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from tests import domains
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader
from ruamel.yaml import YAML

from etilc_msgs_py import names
from etilc_msgs_py.convert import parse_number
from etilc_msgs_py.qos import LOOP_QOS
from etilc_ros.recording import BagRecorder, RecorderError, SplitBagWriter, jazzy_typestore
from etilc_ros.recording.bag import FAULT_ENV, RECORDING_DIR, SPLIT_STEPS, recover_bag
from etilc_ros.recording.core import PART_STATS_TOPIC
from etilc_ros.nodes.recorder import CLOSED_LINE, parse_counts
from etilc_ros.recording.synthetic import iteration_samples, report_values

REPO = Path(__file__).resolve().parents[1]
STORAGES = ("mcap", "sqlite3")
SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
TS = jazzy_typestore()
JS = "sensor_msgs/msg/JointState"
DS = "diagnostic_msgs/msg/DiagnosticStatus"


# -- helpers ------------------------------------------------------------------------------
def joint_state_cdr(stamp_ns: int, q: list[float]) -> bytes:
    T = TS.types
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    msg = T[JS](header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                                frame_id=""),
                name=["joint1", "joint2"], position=np.array(q, dtype=float), velocity=np.zeros(2),
                effort=np.zeros(0))
    return bytes(TS.serialize_cdr(msg, JS))


def status_cdr(message: str, values: dict[str, str]) -> bytes:
    T = TS.types
    msg = T[DS](level=0, name="test", message=message, hardware_id="",
                values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()])
    return bytes(TS.serialize_cdr(msg, DS))


def read_counts(bag: Path) -> dict[str, int]:
    with Reader(bag) as reader:
        counts = {c.topic: 0 for c in reader.connections}
        for conn, _, _ in reader.messages():
            counts[conn.topic] += 1
        # the metadata's counts agree with what the storage files hold
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        assert reader.message_count == sum(counts.values())
    return counts


def metadata(bag: Path) -> dict:
    return YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def stamp_ns(msg: object) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec  # type: ignore[attr-defined]


def read_messages(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """Deserialized messages per topic, (log time, message), with AnyReader (the bag's own msgdefs)."""
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([bag]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def ros_env() -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domains.claim(100, 200)),  # held until the run ends
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}


class Proc:
    """A child process whose output lines are collected by a thread."""

    def __init__(self, argv: list[str], env: dict[str, str], new_session: bool = False) -> None:
        self.argv = argv
        self.popen = subprocess.Popen(argv, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True, start_new_session=new_session)
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))
            self._queue.put(line)

    def wait_for_line(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(text in line for line in self.lines):
            if self.popen.poll() is not None and not self._reader.is_alive():
                raise AssertionError(f"{self.argv[2]} exited ({self.popen.returncode}) before {text!r}:\n{self.output}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no {text!r} from {self.argv[2]} within {timeout_s} s:\n{self.output}")
            time.sleep(0.02)

    def wait(self, timeout_s: float) -> int:
        rc = self.popen.wait(timeout=timeout_s)
        self._reader.join(5.0)
        return rc

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            os.kill(self.popen.pid, sig)

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def end(self) -> None:
        """SIGINT, then SIGKILL after 10 s; by PID."""
        if self.popen.poll() is None:
            os.kill(self.popen.pid, signal.SIGINT)
            try:
                self.popen.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                os.kill(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=5.0)
        self._reader.join(5.0)


@pytest.fixture
def procs() -> Iterator[list[Proc]]:
    started: list[Proc] = []
    yield started
    for p in reversed(started):
        p.end()


def start_recorder(procs: list[Proc], env: dict[str, str], bag: Path, storage: str, new_session: bool = False) -> Proc:
    rec = Proc([sys.executable, "-m", "etilc_ros.nodes.recorder", "--out", str(bag), "--storage", storage], env,
               new_session)
    procs.append(rec)
    rec.wait_for_line("etilc_recorder: recording", 30.0)
    return rec


def start_synthetic(procs: list[Proc], env: dict[str, str], *extra: str) -> Proc:
    pub = Proc([sys.executable, "-m", "etilc_ros.recording.synthetic", "--iterations", "3", "--samples", "500",
                "--dt", "0.01", *extra], env)
    procs.append(pub)
    return pub


def wait_for_parts(bag: Path, n: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if len(metadata(bag)["relative_file_paths"]) >= n:
                return
        except (OSError, KeyError, TypeError):
            pass
        if time.monotonic() > deadline:
            raise AssertionError(f"{bag} did not reach {n} closed parts within {timeout_s} s")
        time.sleep(0.05)


# -- the writer, without ROS --------------------------------------------------------------
@pytest.mark.parametrize("storage", STORAGES)
def test_split_writer_is_a_valid_bag_at_every_step(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    writer = SplitBagWriter(bag, storage=storage)
    writer.open()
    assert read_counts(bag) == {}  # valid (empty) from the start
    writer.add_topic(names.JOINT_STATES, JS)
    writer.add_topic(names.ITERATION_REPORT, DS)
    for k in range(3):
        for i in range(10):
            writer.write(names.JOINT_STATES, k * 1000 + i, joint_state_cdr(k * 1000 + i, [k, i]))
        writer.write(names.ITERATION_REPORT, k * 1000 + 50, status_cdr(f"iteration {k}", {"k": str(k)}))
        # the open part is not in the bag yet; the closed ones are
        assert read_counts(bag).get(names.JOINT_STATES, 0) == 10 * k
        written = writer.split()
        assert written == bag / f"bag_{k}{SUFFIX[storage]}"
        assert read_counts(bag) == {names.JOINT_STATES: 10 * (k + 1), names.ITERATION_REPORT: k + 1}
    writer.write(names.JOINT_STATES, 5000, joint_state_cdr(5000, [9, 9]))
    writer.close()
    assert not (bag / RECORDING_DIR).exists()
    meta = metadata(bag)
    assert meta["version"] == 9 and meta["storage_identifier"] == storage
    assert meta["relative_file_paths"] == [f"bag_{i}{SUFFIX[storage]}" for i in range(4)]
    assert [f["message_count"] for f in meta["files"]] == [11, 11, 11, 1]
    assert meta["message_count"] == 34
    assert isinstance(meta["custom_data"], dict) and meta["ros_distro"] == "jazzy"
    msgs = read_messages(bag)
    assert [stamp_ns(m) for _, m in msgs[names.JOINT_STATES]] == [k * 1000 + i for k in range(3) for i in range(10)] + [5000]
    assert [m.message for _, m in msgs[names.ITERATION_REPORT]] == ["iteration 0", "iteration 1", "iteration 2"]
    with AnyReader([bag]) as reader:  # message definitions and type hashes of ROS 2 Jazzy
        for conn in reader.connections:
            assert conn.digest == TS.hash_rihs01(conn.msgtype)
            assert conn.msgdef.data


@pytest.mark.parametrize("storage", STORAGES)
def test_split_writer_killed_mid_part_keeps_the_closed_parts(tmp_path: Path, storage: str) -> None:
    """A child writes two closed parts and half a third, then dies with SIGKILL."""
    bag = tmp_path / "bag"
    script = (
        "import os, signal, sys\n"
        "from etilc_ros.recording import SplitBagWriter\n"

        f"w = SplitBagWriter({str(bag)!r}, storage={storage!r}); w.open(); w.add_topic('/joint_states', {JS!r})\n"
        "for k in range(3):\n"
        "    for i in range(2000 if k == 2 else 100):\n"
        "        w.write('/joint_states', k * 10**6 + i, bytes(120))\n"
        "    if k < 2: w.split()\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == -signal.SIGKILL, result.stderr
    assert read_counts(bag) == {names.JOINT_STATES: 200}
    assert (bag / RECORDING_DIR).exists()  # the part in progress is what was lost
    assert len(metadata(bag)["relative_file_paths"]) == 2


CHILD_RECORDER = """
import sys
from etilc_ros.recording import BagRecorder, SplitBagWriter
from tests.test_recording import FakeClock, joint_state_cdr, status_cdr
bag, storage = sys.argv[1], sys.argv[2]
clock = FakeClock()
rec = BagRecorder(SplitBagWriter(bag, storage=storage), threaded=False, clock=clock)
rec.start()
rec.declare('/joint_states', 'sensor_msgs/msg/JointState', [])
rec.declare('/etilc/iteration_report', 'diagnostic_msgs/msg/DiagnosticStatus', [])
for k in range(3):
    for i in range(50):
        rec.put('/joint_states', k * 1000 + i, joint_state_cdr(k * 1000 + i, [k, i]))
    rec.put('/etilc/iteration_report', k * 1000 + 60, status_cdr(f'iteration {k}', {'k': str(k)}))
    clock.now += 1.0
    rec.poll()  # the grace time has passed: the iteration's part closes
    print('announced', rec.stats.reports, rec.stats.last_report_k, flush=True)
rec.stop()
"""


def report_ks(bag: Path) -> list[int]:
    return [int({kv.key: kv.value for kv in m.values}["k"]) for _, m in read_messages(bag).get(names.ITERATION_REPORT, [])]


@pytest.mark.parametrize("storage", STORAGES)
def test_a_kill_at_any_step_of_a_split_loses_nothing_announced(tmp_path: Path, storage: str) -> None:
    """The recorder SIGKILLs itself at each step of the split of part 1 (FAULT_ENV). Whatever it had
    announced is listed in metadata.yaml there and then; no temp file is in the bag; `recover_bag`
    lists the part whenever its writer had closed, and then the bag is exactly what a clean split gives."""
    for step in SPLIT_STEPS:
        bag = tmp_path / step / "bag"
        bag.parent.mkdir()
        env = {**os.environ, FAULT_ENV: f"{step}@1", "PYTHONPATH": str(REPO)}
        child = subprocess.run([sys.executable, "-c", CHILD_RECORDER, str(bag), storage], cwd=REPO, env=env,
                               capture_output=True, text=True, timeout=60)
        assert child.returncode == -signal.SIGKILL, (step, child.stderr)
        announced = [tuple(map(int, line.split()[1:])) for line in child.stdout.splitlines()]
        assert announced == [(1, 0)], (step, announced)  # part 0 announced; killed inside the split of part 1
        listed = report_ks(bag)  # as the killed recorder left the bag, unrepaired
        assert listed[: announced[-1][0]] == list(range(announced[-1][0])), (step, listed)
        assert listed == ([0, 1] if SPLIT_STEPS.index(step) >= SPLIT_STEPS.index("listed") else [0]), step
        assert sorted(p.name for p in bag.iterdir() if p.name.endswith(".tmp")) == [], step
        read_counts(bag)  # metadata and storage files agree

        recovery = recover_bag(bag)
        closed = step != "begin"
        assert report_ks(bag) == ([0, 1] if closed else [0]), (step, recovery)
        unlisted_before = SPLIT_STEPS.index(step) < SPLIT_STEPS.index("listed")
        assert recovery.recovered == ([f"bag_1{SUFFIX[storage]}"] if closed and unlisted_before else []), step
        assert recovery.lost == ([] if closed else [f"bag_1{SUFFIX[storage]}"]), step
        assert list(bag.rglob("*.tmp")) == [], step
        assert (bag / RECORDING_DIR).exists() == (not closed), step  # only a never-closed part stays there
        counts = read_counts(bag)
        assert counts == {names.JOINT_STATES: 100 if closed else 50, names.ITERATION_REPORT: 2 if closed else 1,
                          PART_STATS_TOPIC: 2 if closed else 1}, step
        meta = metadata(bag)
        assert meta["relative_file_paths"] == [f"bag_{i}{SUFFIX[storage]}" for i in range(2 if closed else 1)]
        assert meta["message_count"] == sum(f["message_count"] for f in meta["files"]) == sum(counts.values())
        stats = [{kv.key: kv.value for kv in m.values} for _, m in read_messages(bag)[PART_STATS_TOPIC]]
        assert [(v["part"], v["messages"], v["report_k"]) for v in stats] == [("0", "51", "0"), ("1", "51", "1")][: len(stats)]
        assert str(recover_bag(bag)) == f"{bag}: listed 0 more part(s)" + (
            "" if closed else f"; lost open part(s) bag_1{SUFFIX[storage]} (never closed, left in {RECORDING_DIR}/)")


def test_recovery_of_a_bag_killed_the_old_way(tmp_path: Path) -> None:
    """The ordering before this fix: file moved, part directory removed, metadata.yaml.tmp written, not
    renamed. The file's embedded metadata is enough to list it; the stray temp file goes."""
    bag = tmp_path / "bag"
    writer = SplitBagWriter(bag, storage="mcap", fsync=False)
    writer.open()
    writer.add_topic(names.JOINT_STATES, JS)
    for k in range(2):
        for i in range(20):
            writer.write(names.JOINT_STATES, k * 100 + i, joint_state_cdr(k * 100 + i, [k, i]))
        writer.split()
        if k == 0:
            only_part_0 = (bag / "metadata.yaml").read_text()
    writer.close()
    (bag / "metadata.yaml").write_text(only_part_0)  # part 1 in place, unlisted, its directory gone
    (bag / "metadata.yaml.tmp").write_text("half")
    assert read_counts(bag) == {names.JOINT_STATES: 20}
    recovery = recover_bag(bag, fsync=False)
    assert recovery.recovered == ["bag_1.mcap"] and recovery.removed == ["metadata.yaml.tmp"]
    assert read_counts(bag) == {names.JOINT_STATES: 40}
    assert [stamp_ns(m) for _, m in read_messages(bag)[names.JOINT_STATES]] == [k * 100 + i for k in range(2) for i in range(20)]
    assert metadata(bag)["custom_data"]["etilc.recovered"] == "bag_1.mcap"


def test_loss_is_written_into_the_bag(tmp_path: Path) -> None:
    """Sequence gaps the node found go into the part's stats message and the metadata's custom_data."""
    rec, writer, clock = inline_recorder(tmp_path)
    state = joint_state_cdr(0, [0, 0])
    rec.put_batch([(names.JOINT_STATES, i, state, 3 if i == 4 else 0) for i in range(10)])
    rec.put(names.ITERATION_REPORT, 20, status_cdr("r", {"k": "0"}))
    rec.put_batch([(names.JOINT_STATES, 30, state, 2)])  # the next iteration: part 0 closes first
    rec.stop()
    assert (rec.stats.sequence_gaps, rec.stats.lost, rec.stats.reports, rec.stats.last_report_k) == (5, 5, 1, 0)
    stats = [{kv.key: kv.value for kv in m.values} for _, m in read_messages(tmp_path / "bag")[PART_STATS_TOPIC]]
    assert [(v["part"], v["sequence_gaps"], v.get(f"sequence_gaps.{names.JOINT_STATES}")) for v in stats] == [
        ("0", "3", "3"), ("1", "2", "2")]
    assert stats[1]["total.sequence_gaps"] == "5"
    assert metadata(tmp_path / "bag")["custom_data"]["etilc.sequence_gaps"] == "5"


def test_a_bad_fault_setting_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(FAULT_ENV, "halfway")
    with pytest.raises(RecorderError, match=r"ETILC_RECORDER_FAULT='halfway': give STEP or STEP@PART"):
        SplitBagWriter(tmp_path / "bag")


def test_split_writer_refuses_an_existing_bag_and_unknown_types(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    with pytest.raises(RecorderError, match="exists already, not overwriting"):
        SplitBagWriter(tmp_path / "bag").open()
    with pytest.raises(RecorderError, match="storage"):
        SplitBagWriter(tmp_path / "other", storage="rosbag1")
    writer = SplitBagWriter(tmp_path / "new")
    writer.open()
    with pytest.raises(RecorderError, match="not in the ROS 2 Jazzy typestore"):
        writer.add_topic("/x", "my_msgs/msg/Nothing")
    with pytest.raises(RecorderError, match="not declared"):
        writer.write("/y", 1, b"")
    writer.close()


# -- the split rule, without ROS ----------------------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def inline_recorder(tmp_path: Path, **kwargs: object) -> tuple[BagRecorder, SplitBagWriter, FakeClock]:
    clock = FakeClock()
    writer = SplitBagWriter(tmp_path / "bag", fsync=False)
    rec = BagRecorder(writer, threaded=False, clock=clock, **kwargs)  # type: ignore[arg-type]
    rec.start()
    rec.declare(names.JOINT_STATES, JS, [])
    rec.declare(names.ITERATION_REPORT, DS, [])
    rec.declare(names.TRIAL_STATUS, DS, [])
    return rec, writer, clock


def test_split_comes_with_the_next_loop_message_after_a_report(tmp_path: Path) -> None:
    rec, writer, clock = inline_recorder(tmp_path)
    state = joint_state_cdr(0, [0, 0])
    report = status_cdr("r", {})
    for i in range(5):
        rec.put(names.JOINT_STATES, i, state)
    rec.put(names.ITERATION_REPORT, 10, report)
    rec.put(names.TRIAL_STATUS, 11, report)  # a status right after the report stays with it
    assert len(writer.parts) == 0
    rec.put(names.JOINT_STATES, 20, state)  # the next iteration begins: the part closes first
    assert [p.count for p in writer.parts] == [7 + 1]  # + the part's stats message
    rec.stop()
    assert [p.count for p in writer.parts] == [8, 1 + 1]


def test_split_after_the_grace_time_and_none_for_reports_alone(tmp_path: Path) -> None:
    rec, writer, clock = inline_recorder(tmp_path, split_grace_s=0.5, max_part_s=0)
    report = status_cdr("r", {})
    for i in range(3):  # a late joiner's transient-local history: reports only, no split
        rec.put(names.ITERATION_REPORT, i, report)
    clock.now = 10.0
    rec.poll()
    assert writer.parts == []
    rec.put(names.JOINT_STATES, 5, joint_state_cdr(5, [0, 0]))
    rec.put(names.ITERATION_REPORT, 6, report)
    clock.now = 10.4
    rec.poll()
    assert writer.parts == []
    clock.now = 10.6
    rec.poll()
    assert [p.count for p in writer.parts] == [5 + 1]
    rec.stop()


def test_split_when_a_part_is_open_too_long(tmp_path: Path) -> None:
    rec, writer, clock = inline_recorder(tmp_path, max_part_s=2.0)
    rec.put(names.JOINT_STATES, 1, joint_state_cdr(1, [0, 0]))
    clock.now = 1.9
    rec.put(names.JOINT_STATES, 2, joint_state_cdr(2, [0, 0]))
    assert writer.parts == []
    clock.now = 2.1
    rec.poll()
    assert [p.count for p in writer.parts] == [2 + 1]
    rec.stop()


def test_threaded_recorder_writes_everything_before_closing(tmp_path: Path) -> None:
    writer = SplitBagWriter(tmp_path / "bag", fsync=False)
    rec = BagRecorder(writer)
    rec.start()
    rec.declare(names.JOINT_STATES, JS, [])
    rec.declare(names.ITERATION_REPORT, DS, [])
    state = joint_state_cdr(0, [0, 0])
    for k in range(3):
        rec.put_batch([(names.JOINT_STATES, k * 100 + i, state) for i in range(50)])
        rec.put(names.ITERATION_REPORT, k * 100 + 60, status_cdr("r", {}))
    rec.stop()
    assert rec.stats.written == 153 and rec.stats.parts == 3
    assert [p.count for p in writer.parts] == [51 + 1, 52, 52]
    assert read_counts(tmp_path / "bag") == {names.JOINT_STATES: 150, names.ITERATION_REPORT: 3, PART_STATS_TOPIC: 3}
    assert (rec.stats.reports, rec.stats.committed, rec.stats.lost) == (3, 153, 0)


# -- the node, against a synthetic stack ----------------------------------------------------
@pytest.mark.ros
@pytest.mark.parametrize("storage", STORAGES)
def test_recorder_round_trip(tmp_path: Path, procs: list[Proc], storage: str) -> None:
    env = ros_env()
    bag = tmp_path / "run"
    rec = start_recorder(procs, env, bag, storage)
    published_from = time.time_ns()
    pub = start_synthetic(procs, env)
    assert pub.wait(60.0) == 0, pub.output
    published_until = time.time_ns()
    wait_for_parts(bag, 3, 20.0)  # the last part closes split_grace_s after the last report
    rec.signal(signal.SIGINT)
    assert rec.wait(30.0) == 0, rec.output
    assert "sequence gaps 0" in rec.output, rec.output

    assert read_counts(bag) == {names.JOINT_STATES: 1500, names.EFFORT_COMMAND: 1500, names.ITERATION_REPORT: 3,
                                PART_STATS_TOPIC: 3}
    meta = metadata(bag)
    assert meta["relative_file_paths"] == [f"run_{k}{SUFFIX[storage]}" for k in range(3)]
    assert [f["message_count"] for f in meta["files"]] == [1002, 1002, 1002]
    assert (meta["custom_data"]["etilc.reports"], meta["custom_data"]["etilc.sequence_gaps"]) == ("3", "0")
    msgs = read_messages(bag)
    # log time = receive time on the system clock (the stamps are the synthetic trial times)
    log_times = [t for topic in msgs.values() for t, _ in topic]
    assert published_from < min(log_times) and max(log_times) < published_until
    assert [t for t, _ in msgs[names.JOINT_STATES]] == sorted(t for t, _ in msgs[names.JOINT_STATES])
    states = [stamp_ns(m) for _, m in msgs[names.JOINT_STATES]]
    commands = [stamp_ns(m) for _, m in msgs[names.EFFORT_COMMAND]]
    expected = [s for k in range(3) for s in iteration_samples(k, 500, 0.01)]
    assert states == commands == [s.stamp_ns for s in expected]  # one command per state, in order
    got_q = np.array([m.position for _, m in msgs[names.JOINT_STATES]])
    np.testing.assert_array_equal(got_q, np.array([s.q for s in expected]))
    np.testing.assert_array_equal(np.array([m.effort for _, m in msgs[names.EFFORT_COMMAND]]),
                                  np.array([s.tau for s in expected]))
    for k, (_, report) in enumerate(msgs[names.ITERATION_REPORT]):
        values = {kv.key: kv.value for kv in report.values}
        want = report_values(k, iteration_samples(k, 500, 0.01), "etilc")
        assert set(values) == {str(key) for key in want}
        for key, value in want.items():
            assert (parse_number(values[key]) if isinstance(value, (int, float)) else values[key]) == value, key
    # each part is one iteration: its states, its commands, its report
    for name in meta["relative_file_paths"]:
        with Reader(bag / name) as part:
            counts = {c.topic: c.msgcount for c in part.connections}
            assert counts[names.JOINT_STATES] == counts[names.EFFORT_COMMAND] == 500
            assert counts[names.ITERATION_REPORT] == counts[PART_STATS_TOPIC] == 1
    for k, (_, stats) in enumerate(msgs[PART_STATS_TOPIC]):  # the recorder's own account of each part
        values = {kv.key: kv.value for kv in stats.values}
        assert values["part"] == str(k) and values["report_k"] == str(k) and values["sequence_gaps"] == "0"
        assert values[f"messages.{names.JOINT_STATES}"] == values[f"messages.{names.EFFORT_COMMAND}"] == "500"
        assert values["messages"] == "1001"
    with Reader(bag) as reader:  # offered QoS: the publishers', as ros2 bag play needs
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}  # type: ignore[union-attr]
        assert qos[names.ITERATION_REPORT][0].durability == QosDurability.TRANSIENT_LOCAL
        assert qos[names.ITERATION_REPORT][0].reliability == QosReliability.RELIABLE
        # the loop topics as the contract has them (best effort since the loop's QoS change)
        assert qos[names.JOINT_STATES][0].reliability == QosReliability(int(LOOP_QOS.reliability))
        assert qos[names.JOINT_STATES][0].durability == QosDurability.VOLATILE


@pytest.mark.ros
@pytest.mark.parametrize("storage", STORAGES)
def test_recorder_killed_mid_iteration_keeps_every_completed_iteration(
    tmp_path: Path, procs: list[Proc], storage: str
) -> None:
    env = ros_env()
    bag = tmp_path / "run"
    rec = start_recorder(procs, env, bag, storage)
    pub = start_synthetic(procs, env, "--hold")  # 2 iterations, half of the third, then waits
    pub.wait_for_line("holding after", 60.0)
    wait_for_parts(bag, 2, 20.0)
    time.sleep(0.5)  # the recorder has the third iteration's first half in its open part
    rec.signal(signal.SIGKILL)
    assert rec.wait(10.0) == -signal.SIGKILL

    assert read_counts(bag) == {names.JOINT_STATES: 1000, names.EFFORT_COMMAND: 1000, names.ITERATION_REPORT: 2,
                                PART_STATS_TOPIC: 2}
    msgs = read_messages(bag)
    expected = [s.stamp_ns for k in range(2) for s in iteration_samples(k, 500, 0.01)]
    assert [stamp_ns(m) for _, m in msgs[names.JOINT_STATES]] == expected
    assert [stamp_ns(m) for _, m in msgs[names.EFFORT_COMMAND]] == expected
    assert [m.message.split(":")[0] for _, m in msgs[names.ITERATION_REPORT]] == ["iteration 0 of etilc",
                                                                                 "iteration 1 of etilc"]
    # the third iteration had begun in the recorder (its first state opened part 2), and only
    # that open part was lost: it is left, unlisted, under .recording/
    assert (bag / RECORDING_DIR / "run_2" / f"run_2{SUFFIX[storage]}").exists()
    assert not (bag / f"run_2{SUFFIX[storage]}").exists()


@pytest.mark.ros
@pytest.mark.parametrize(("storage", "how"), [("sqlite3", "ctrl-c"), ("mcap", "sigterm")])
def test_signals_close_the_bag_without_a_traceback(tmp_path: Path, procs: list[Proc], storage: str, how: str) -> None:
    """Ctrl-C in a terminal: SIGINT to the recorder's whole process group, and the launcher's own SIGINT
    right after (the second used to raise KeyboardInterrupt inside the close and lose the open part);
    or SIGTERM twice. The bag closes with the half iteration in progress, exit 0, no traceback."""
    env = ros_env()
    bag = tmp_path / "run"
    rec = start_recorder(procs, env, bag, storage, new_session=True)  # its own group, as a terminal's job
    pub = start_synthetic(procs, env, "--hold")
    pub.wait_for_line("holding after", 60.0)
    wait_for_parts(bag, 2, 20.0)
    time.sleep(0.5)  # the third iteration's first half is in the open part
    if how == "ctrl-c":
        os.killpg(rec.popen.pid, signal.SIGINT)
        time.sleep(0.005)
        rec.signal(signal.SIGINT)
    else:
        rec.signal(signal.SIGTERM)
        rec.signal(signal.SIGTERM)
    assert rec.wait(30.0) == 0, rec.output
    assert "Traceback" not in rec.output and "Error" not in rec.output, rec.output
    assert not (bag / RECORDING_DIR).exists() and list(bag.rglob("*.tmp")) == []
    assert read_counts(bag) == {names.JOINT_STATES: 1250, names.EFFORT_COMMAND: 1250, names.ITERATION_REPORT: 2,
                                PART_STATS_TOPIC: 3}
    closing = next(line for line in rec.lines if line.startswith(CLOSED_LINE))
    counts = parse_counts(closing)
    assert (counts["reports"], counts["last_report_k"], counts["parts"], counts["lost"]) == (2, 1, 3, 0), closing


@pytest.mark.ros
def test_recorder_killed_inside_a_split_and_recovered(tmp_path: Path, procs: list[Proc]) -> None:
    """The real recorder SIGKILLed after iteration 1's file was moved into the bag, before metadata.yaml
    listed it (FAULT_ENV); `--recover` lists it."""
    env = {**ros_env(), FAULT_ENV: "moved@1"}
    bag = tmp_path / "run"
    rec = start_recorder(procs, env, bag, "sqlite3")
    start_synthetic(procs, env, "--hold")
    assert rec.wait(60.0) == -signal.SIGKILL, rec.output
    assert len(metadata(bag)["relative_file_paths"]) == 1 and (bag / "run_1.db3").exists()
    assert list(bag.glob("*.tmp")) == []
    result = subprocess.run([sys.executable, "-m", "etilc_ros.nodes.recorder", "--recover", str(bag)], cwd=REPO,
                            env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"etilc_recorder: recovered {bag}: listed 1 more part(s) (run_1.db3)"
    assert read_counts(bag) == {names.JOINT_STATES: 1000, names.EFFORT_COMMAND: 1000, names.ITERATION_REPORT: 2,
                                PART_STATS_TOPIC: 2}
    assert not (bag / RECORDING_DIR).exists() or list((bag / RECORDING_DIR).iterdir()) == []


@pytest.mark.ros
def test_recorder_refuses_to_overwrite_a_bag(tmp_path: Path) -> None:
    bag = tmp_path / "old"
    bag.mkdir()
    (bag / "keep.txt").write_text("x")
    result = subprocess.run([sys.executable, "-m", "etilc_ros.nodes.recorder", "--out", str(bag)], cwd=REPO,
                            env=ros_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "ERROR:" in result.stderr and "exists already, not overwriting" in result.stderr
    assert sorted(p.name for p in bag.iterdir()) == ["keep.txt"]


@pytest.mark.ros
def test_recorder_node_in_process_with_ready_check(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The class, as an in-process launcher would use it: spun with another node, ready when matched,
    watched on /diagnostics, asked through its flush service whether it holds the last report."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState

    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    from etilc_msgs_py.convert import effort_command, joint_state, status, status_values
    from etilc_msgs_py.qos import DIAGNOSTICS_QOS, LOOP_QOS, REPORT_QOS
    from etilc_ros.nodes.recorder import FLUSH_SERVICE, RecorderNode, parse_counts

    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    executor = SingleThreadedExecutor(context=context)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    try:
        recorder = RecorderNode(tmp_path / "bag", storage="sqlite3", context=context)
        source = Node("etilc_test_source", context=context)
        states = source.create_publisher(JointState, names.JOINT_STATES, LOOP_QOS)
        commands = source.create_publisher(JointState, names.EFFORT_COMMAND, LOOP_QOS)
        reports = source.create_publisher(DiagnosticStatus, names.ITERATION_REPORT, REPORT_QOS)
        executor.add_node(recorder)
        executor.add_node(source)
        spinner.start()
        deadline = time.monotonic() + 20.0
        while not recorder.is_ready()[0]:
            assert time.monotonic() < deadline, recorder.is_ready()[1]
            time.sleep(0.05)
        joints = ("joint1", "joint2")
        for k in range(2):
            for i in range(200):
                stamp = 10**9 * (k + 1) + i * 10**6
                states.publish(joint_state(stamp, joints, np.array([k, i], float), np.zeros(2)))
                commands.publish(effort_command(stamp, joints, np.array([i, k], float)))
                time.sleep(0.0005)
            reports.publish(status("etilc_trial_manager", f"iteration {k}", {"k": k, "J": 0.5**k}))
        # the launcher's question at the end: "do you hold the report of iteration 1?" (the flush
        # service, until last_report_k says so), and the heartbeat it watches meanwhile
        heartbeats: list[dict[str, str]] = []
        source.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                                   lambda msg: heartbeats.extend(status_values(s) for s in msg.status
                                                                 if s.name == names.RECORDER_NODE), DIAGNOSTICS_QOS)
        flush = source.create_client(Trigger, FLUSH_SERVICE)
        assert flush.wait_for_service(timeout_sec=10.0)
        deadline = time.monotonic() + 20.0
        while True:
            future = flush.call_async(Trigger.Request())
            while not future.done():
                assert time.monotonic() < deadline
                time.sleep(0.01)
            answer = future.result()
            counts = parse_counts(answer.message)
            if counts["last_report_k"] == 1:
                break
            assert time.monotonic() < deadline, answer.message
            time.sleep(0.05)
        assert answer.success
        # both iterations listed in metadata.yaml when the answer says so: no split grace to wait for
        assert len(metadata(tmp_path / "bag")["relative_file_paths"]) == 2
        assert (counts["reports"], counts["parts"], counts["lost"], counts["committed"]) == (2, 2, 0, 802)
        while not any(h.get("reports") == "2" for h in heartbeats):
            assert time.monotonic() < deadline, heartbeats[-1:]
            time.sleep(0.05)
        beat = next(h for h in heartbeats if h.get("reports") == "2")
        assert (beat["state"], beat["last_report_k"], beat["lost"], beat["storage"]) == ("recording", "1", "0", "sqlite3")
        assert parse_counts(recorder.is_ready()[1] + " " + recorder.counts_text())["reports"] == 2
        recorder.close()  # from this thread, while the executor spins: safe
        assert recorder.stats["sequence_gaps"] == 0
    finally:
        executor.shutdown(timeout_sec=5.0)
        spinner.join(5.0)
        for node in executor.get_nodes():
            node.destroy_node()
        rclpy.shutdown(context=context)
    assert read_counts(tmp_path / "bag") == {names.JOINT_STATES: 400, names.EFFORT_COMMAND: 400,
                                             names.ITERATION_REPORT: 2, PART_STATS_TOPIC: 2}
    assert len(metadata(tmp_path / "bag")["relative_file_paths"]) == 2
