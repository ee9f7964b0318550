"""The floor of the loop: a bare rclpy round trip between two processes at the loop's rate, no work.

`etilc launch` measures it for a few seconds before a realtime trial (does this machine hold the
rate?), and `bench/pingpong.py` measures it as the yardstick of the stack's loop; both call
`run_floor` here, so both measure the same thing.

Two processes, as the stack's simulator and controller: the *arm* publishes a 2-joint
`sensor_msgs/JointState` (names, 2 positions, 2 velocities, 2 efforts, as `etilc_sim` does)
every period, paced by the simulator's own loop (`etilc_ros.nodes.sim.pace`); the *echo*
answers each one with a `JointState` of names and 2 efforts carrying the state's stamp (as the
controller's command does), computing nothing. Same QoS (`LOOP_QOS`, best effort), the same
executor (`make_executor`), the same `SCHED_FIFO` priority (`prepare_realtime`, before rclpy
starts its threads) and the same garbage-collector settings as the stack's node processes.

The arm counts with the simulator's `LoopStatistics` and the simulator's definitions: a tick is
late when no answer to the state published at the previous tick has arrived; the latency of
every answered state is recorded (late answers included); states never answered are counted
apart. It also records the longest run of consecutive late ticks (`late_run_max`), the figure
that `trial.max_bad_samples` bounds in a trial.

"Holds the rate" (`judge`, pure): the late fraction is at most `max_late_fraction` AND the
longest run of late ticks is shorter than `max_stall_fraction * trial.max_bad_samples` samples
(an iteration is invalid when more than `trial.max_bad_samples` consecutive samples are late).
The launcher's defaults (etilc_launcher.floor.*): 2 % and 0.5 x 20 = 10 samples. Measured at
1 kHz on a 2-vCPU VM: alone 0-0.4 % late (holds; 0 of 3000 on 2026-12-18); beside
../shared/tools/steal.py's defaults (15 % of each CPU in 1-6 ms bursts at SCHED_FIFO 98) 5-14 %
late (does not; 11-14 % in five 2-3 s measurements on 2026-12-18, other work running too).

    python -m etilc_ros.floor --role echo|arm ...   (the two child processes; run_floor starts them)

Nothing here imports rclpy at module level: the criterion is usable without ROS.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:  # the launcher's config section; the measurement needs no config
    from etilc_ros.config import FloorCriterion

STATE_TOPIC = "/etilc_pingpong/state"
COMMAND_TOPIC = "/etilc_pingpong/command"
JOINTS = ["joint1", "joint2"]
WARMUP_S = 1.0  # not counted: discovery settles, caches warm (1000 ticks at 1 kHz)
DRAIN_TICKS = 50  # after the last counted state, time for its answer
ECHO_TIMEOUT_S = 30.0  # for the echo to appear (discovery on a loaded machine)


class FloorError(RuntimeError):
    """The bare round trip could not be measured (a child process failed or did not finish)."""


# -- the criterion (pure; etilc_ros.config.FloorCriterion holds its limits) -------------------------
@dataclass(frozen=True)
class FloorFigures:
    """What one floor measured: `LoopStatistics` counts and latencies, plus the longest late run."""

    rate_hz: float
    ticks: int
    late: int
    late_run_max: int
    unanswered: int
    latency_p50_s: float
    latency_p99_s: float
    latency_max_s: float
    scheduling: str = ""

    @property
    def late_fraction(self) -> float:
        return self.late / self.ticks if self.ticks else 0.0

    @property
    def duration_s(self) -> float:
        return self.ticks / self.rate_hz

    @classmethod
    def from_dict(cls, figures: dict[str, Any]) -> FloorFigures:
        """From `run_floor`'s dict."""
        return cls(rate_hz=float(figures["rate_hz"]), ticks=int(figures["ticks"]), late=int(figures["late"]),
                   late_run_max=int(figures["late_run_max"]), unanswered=int(figures["unanswered"]),
                   latency_p50_s=float(figures["latency_p50_s"]), latency_p99_s=float(figures["latency_p99_s"]),
                   latency_max_s=float(figures["latency_max_s"]), scheduling=str(figures.get("scheduling", "")))


@dataclass(frozen=True)
class FloorVerdict:
    """`holds`: the machine holds the rate; `reason`: which limit it passed, '' when it holds."""

    holds: bool
    reason: str = ""


def judge(figures: FloorFigures, criterion: FloorCriterion, max_bad_samples: int) -> FloorVerdict:
    """Does the machine hold the rate? Late fraction at most `max_late_fraction`, and the longest
    run of late ticks shorter than `max_stall_fraction * max_bad_samples` samples. A stall limit
    of 0 samples (`max_stall_fraction` 0, or `max_bad_samples` 0) never holds."""
    reasons = []
    if figures.ticks <= 0:
        reasons.append("no tick was measured")
    if figures.late_fraction > criterion.max_late_fraction:
        reasons.append(f"late {_percent(figures.late_fraction)} > {_percent(criterion.max_late_fraction)} "
                       f"(etilc_launcher.floor.max_late_fraction)")
    stall_limit = criterion.max_stall_fraction * max_bad_samples
    if not figures.late_run_max < stall_limit:
        reasons.append(f"a stall of {figures.late_run_max} samples, not shorter than {stall_limit:g} "
                       f"(etilc_launcher.floor.max_stall_fraction {criterion.max_stall_fraction:g} x "
                       f"trial.max_bad_samples {max_bad_samples})")
    return FloorVerdict(holds=not reasons, reason="; ".join(reasons))


def _percent(fraction: float) -> str:
    return f"{100 * fraction:.3g} %"


def _ms(seconds: float) -> str:
    return "-" if math.isnan(seconds) else f"{seconds * 1e3:.2f} ms"


def describe(figures: FloorFigures, verdict: FloorVerdict) -> str:
    """The launcher's one line: `machine: bare round trip at 1000 Hz for 3 s: late 0.4 % (12 of
    3000), p99 0.77 ms, max 2.10 ms, longest stall 3 samples: holds the rate`."""
    head = (f"machine: bare round trip at {figures.rate_hz:g} Hz for {figures.duration_s:g} s: "
            f"late {_percent(figures.late_fraction)} ({figures.late} of {figures.ticks}), "
            f"p99 {_ms(figures.latency_p99_s)}, max {_ms(figures.latency_max_s)}, "
            f"longest stall {figures.late_run_max} samples")
    return f"{head}: holds the rate" if verdict.holds else f"{head}: cannot hold the rate ({verdict.reason})"


def _finite_or_none(value: float) -> float | None:
    return None if math.isnan(value) else value


def summary_fields(figures: FloorFigures, verdict: FloorVerdict, criterion: FloorCriterion,
                   max_bad_samples: int) -> dict[str, Any]:
    """The floor as the JSON summary records it (`"floor"`)."""
    return {
        "rate_hz": figures.rate_hz, "duration_s": figures.duration_s, "ticks": figures.ticks, "late": figures.late,
        "late_fraction": figures.late_fraction, "late_run_max": figures.late_run_max, "unanswered": figures.unanswered,
        "latency_p50_s": _finite_or_none(figures.latency_p50_s), "latency_p99_s": _finite_or_none(figures.latency_p99_s),
        "latency_max_s": _finite_or_none(figures.latency_max_s), "scheduling": figures.scheduling,
        "holds": verdict.holds, "verdict": "holds the rate" if verdict.holds else f"cannot hold the rate: {verdict.reason}",
        "criterion": {"max_late_fraction": criterion.max_late_fraction,
                      "max_stall_fraction": criterion.max_stall_fraction, "max_bad_samples": max_bad_samples},
    }


# -- the two processes ------------------------------------------------------------------------
def start_ros(rt_priority: int) -> str:
    """SCHED_FIFO first (rclpy's threads inherit it), then rclpy without its signal handlers."""
    from etilc_ros.nodes.common import prepare_realtime

    scheduling = prepare_realtime(rt_priority)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    return scheduling


def stop_on_signals() -> list[int]:
    """A list that SIGINT and SIGTERM append to (the loops end when it is not empty)."""
    stopping: list[int] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, _frame: stopping.append(number))
    return stopping


def echo_node(**kwargs: object):  # type: ignore[no-untyped-def]
    """The echo: a node answering every state with a command carrying its stamp."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from etilc_msgs_py.qos import LOOP_QOS

    node = Node("etilc_pingpong_echo", **kwargs)  # type: ignore[arg-type]
    reply = JointState(name=list(JOINTS))
    reply.effort = [0.0, 0.0]
    pub = node.create_publisher(JointState, COMMAND_TOPIC, LOOP_QOS)

    def on_state(msg: JointState) -> None:
        reply.header.stamp = msg.header.stamp
        pub.publish(reply)

    node.create_subscription(JointState, STATE_TOPIC, on_state, LOOP_QOS)
    return node


def wait_for_echo(executor, arm, state_pub, timeout_s: float = ECHO_TIMEOUT_S) -> None:  # type: ignore[no-untyped-def]
    """Spin until the echo subscribes to the states and publishes commands."""
    deadline = time.monotonic() + timeout_s
    while state_pub.get_subscription_count() < 1 or arm.count_publishers(COMMAND_TOPIC) < 1:
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise SystemExit(f"floor: the echo did not appear within {timeout_s:g} s")


def run_echo(rt_priority: int) -> int:
    """Answer every state with a command carrying its stamp; until SIGINT or SIGTERM."""
    start_ros(rt_priority)
    import rclpy

    from etilc_ros.nodes.common import make_executor, quiet_garbage_collector

    stopping = stop_on_signals()
    node = echo_node()
    quiet_garbage_collector()
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stopping:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def warmup_ticks(rate_hz: float) -> int:
    return max(1, round(WARMUP_S * rate_hz))


def run_arm(ticks: int, rate_hz: float, rt_priority: int, out: Path) -> int:
    """Publish `ticks` counted states at `rate_hz` (after a warm-up), count as the simulator does."""
    scheduling = start_ros(rt_priority)
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from etilc_msgs_py.convert import set_stamp, stamp_to_ns
    from etilc_msgs_py.qos import LOOP_QOS
    from etilc_ros.control.hold import TickSchedule
    from etilc_ros.metrics import LoopStatistics
    from etilc_ros.nodes.common import make_executor, quiet_garbage_collector
    from etilc_ros.nodes.sim import pace

    period_ns = round(1e9 / rate_hz)
    warmup = warmup_ticks(rate_hz)
    node = Node("etilc_pingpong_arm")
    state = JointState(name=list(JOINTS))
    pub = node.create_publisher(JointState, STATE_TOPIC, LOOP_QOS)
    sent: dict[int, float] = {}  # stamp -> monotonic time it was published
    latency: dict[int, float] = {}  # stamp -> first answer's latency
    answered = [-1]  # stamp of the newest answer

    def on_reply(msg: JointState) -> None:
        now = time.monotonic()
        stamp = stamp_to_ns(msg.header.stamp)
        published = sent.get(stamp)
        if published is not None and stamp not in latency:
            latency[stamp] = now - published
        if stamp > answered[0]:
            answered[0] = stamp

    node.create_subscription(JointState, COMMAND_TOPIC, on_reply, LOOP_QOS)
    executor = make_executor()
    executor.add_node(node)
    wait_for_echo(executor, node, pub)
    quiet_garbage_collector()

    stats = LoopStatistics()
    clock = node.get_clock()
    total = warmup + ticks + DRAIN_TICKS
    loop = {"stamp": 0, "run": 0, "run_max": 0}
    schedule = TickSchedule(period_ns)
    counted: list[int] = []  # stamps of the counted states

    def on_tick(due: int, late_s: float) -> None:
        # the simulator's schedule: a stall past whole periods skips instants, whose samples are late
        first = schedule.index + 1
        schedule.advance(clock.now().nanoseconds, due, int(late_s * 1e9))
        index = schedule.index
        # the samples this tick steps through, counted where they fall in (warmup, warmup + ticks]:
        # a stall across either end still counts exactly `ticks` samples
        on_time = answered[0] == loop["stamp"]
        for sample in range(max(first, warmup + 1), min(index, warmup + ticks) + 1):
            good = on_time and sample == first
            stats.step(good)
            loop["run"] = 0 if good else loop["run"] + 1
            loop["run_max"] = max(loop["run_max"], loop["run"])
        stamp = schedule.stamp_ns
        loop["stamp"] = stamp
        set_stamp(state.header.stamp, stamp)
        state.position = [0.0, 0.0]
        state.velocity = [0.0, 0.0]
        state.effort = [0.0, 0.0]
        sent[stamp] = time.monotonic()
        if warmup <= index < warmup + ticks:
            counted.append(stamp)
        pub.publish(state)

    try:
        pace(executor, period_ns * 1e-9, on_tick, lambda: schedule.index >= total)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    for stamp in counted:
        if stamp in latency:
            stats.answer(latency[stamp])
        else:
            stats.unanswered += 1
    figures = {**stats.as_dict(), "late_run_max": loop["run_max"], "rate_hz": rate_hz, "scheduling": scheduling}
    out.write_text(json.dumps(figures) + "\n")
    return 0


# -- the parent: both processes on one domain, ended by PID ------------------------------------
def end_process(process: subprocess.Popen[bytes], grace_s: float = 5.0) -> None:
    """SIGINT, then SIGKILL, by PID, until the process is gone."""
    for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGKILL, 5.0)):
        if process.poll() is not None:
            return
        os.kill(process.pid, sig)
        try:
            process.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            pass


def run_floor(ticks: int, rate_hz: float = 1000.0, rt_priority: int = 40, env: dict[str, str] | None = None, *,
              hosts: tuple[list[str], list[str]] = ([], []), preexec: Callable[[], None] | None = None
              ) -> dict[str, Any]:
    """One bare round trip of `ticks` counted samples at `rate_hz`, in two child processes at
    SCHED_FIFO `rt_priority` (0: normal; refused: normal) with the whole environment `env` (its
    ROS_DOMAIN_ID and discovery; default this process's); its `LoopStatistics` as a dict, plus `late_run_max`,
    `rate_hz` and `scheduling`. `hosts` prefixes the arm's and the echo's command lines (e.g. `ip
    netns exec NS`: two hosts); `preexec` runs in each child (e.g. PR_SET_PDEATHSIG)."""
    me = [sys.executable, "-m", "etilc_ros.floor"]
    env = dict(os.environ if env is None else env)
    total_s = (warmup_ticks(rate_hz) + ticks + DRAIN_TICKS) / rate_hz
    with contextlib.ExitStack() as stack:
        out = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="etilc-floor-"))) / "arm.json"
        echo = subprocess.Popen([*hosts[1], *me, "--role", "echo", "--rt-priority", str(rt_priority)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=preexec)
        stack.callback(end_process, echo)
        arm = subprocess.Popen([*hosts[0], *me, "--role", "arm", "--rt-priority", str(rt_priority), "--ticks",
                                str(ticks), "--rate-hz", repr(rate_hz), "--out", str(out)], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=preexec)
        stack.callback(end_process, arm)
        try:
            _, err = arm.communicate(timeout=ECHO_TIMEOUT_S + 30.0 + 2.0 * total_s)
        except subprocess.TimeoutExpired:
            raise FloorError(f"the bare round trip did not finish within {ECHO_TIMEOUT_S + 30.0 + 2.0 * total_s:g} s") \
                from None
        if arm.returncode != 0 or not out.exists():
            tail = err.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            raise FloorError(f"the bare round trip failed (status {arm.returncode}): {tail[0]}")
        return json.loads(out.read_text())


def measure(duration_s: float, rate_hz: float, rt_priority: int, env: dict[str, str] | None = None, *,
            preexec: Callable[[], None] | None = None) -> FloorFigures:
    """The floor for about `duration_s` at `rate_hz` (what `etilc launch` measures)."""
    ticks = max(1, round(duration_s * rate_hz))
    return FloorFigures.from_dict(run_floor(ticks, rate_hz, rt_priority, env, preexec=preexec))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="a child of etilc_ros.floor.run_floor")
    parser.add_argument("--role", choices=("arm", "echo"), required=True)
    parser.add_argument("--rt-priority", type=int, default=0)
    parser.add_argument("--ticks", type=int, default=0)
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--out")
    args = parser.parse_args(argv)
    if args.role == "echo":
        return run_echo(args.rt_priority)
    return run_arm(args.ticks, args.rate_hz, args.rt_priority, Path(args.out))


if __name__ == "__main__":
    raise SystemExit(main())
