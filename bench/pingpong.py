"""The floor of the 1 kHz loop: a bare rclpy round trip between two processes, no work at all.

    .venv/bin/python bench/pingpong.py [--ticks 20000] [--rt-priority 40] [--load N] [--json PATH]

Two processes, as the stack's simulator and controller: the *arm* publishes a 2-joint
`sensor_msgs/JointState` (names, 2 positions, 2 velocities, 2 efforts, as `etilc_sim` does)
every millisecond, paced by the simulator's own loop (`etilc_ros.nodes.sim.pace`); the *echo*
answers each one with a `JointState` of names and 2 efforts carrying the state's stamp (as the
controller's command does), computing nothing. Same QoS (`LOOP_QOS`, best effort), the same
executor (`make_executor`: the EventsExecutor driven by `spin_once`), the same `SCHED_FIFO`
priority (`prepare_realtime`, before rclpy starts its threads) and the same garbage-collector
settings as the stack's node processes.

The arm counts with the simulator's `LoopStatistics` and the simulator's definitions: a tick is
late when no answer to the state published at the previous tick has arrived; the latency of
every answered state is recorded (late answers included); states never answered are counted
apart. `--load N` runs N busy processes at normal priority beside it (what SCHED_FIFO buys).
`bench/loop.py` runs this beside every realtime run. Own ROS domain (200..232), discovery on
this host only, every process ended by PID, everything under a timeout.

`--lockstep` is the floor of lockstep instead: no pacing, each answer releases the next state at
once (a state unanswered for 20 ms is sent again, as the simulator does), in one process (both
nodes on one executor, as `--in-process`) or two; `--clock` adds what lockstep adds to each
sample: `/clock` published before every state and taken by the echo's `use_sim_time` clock.
It prints microseconds per round trip.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

STATE_TOPIC = "/etilc_pingpong/state"
COMMAND_TOPIC = "/etilc_pingpong/command"
JOINTS = ["joint1", "joint2"]
PERIOD_NS = 1_000_000
WARMUP_TICKS = 1000  # not counted: discovery settles, caches warm
DRAIN_TICKS = 50  # after the last counted state, time for its answer


def ros_env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def pick_domain() -> int:
    return random.randrange(200, 233)


# -- the two processes ----------------------------------------------------------------------
def _start_ros(rt_priority: int) -> str:
    from etilc_ros.nodes.common import prepare_realtime

    scheduling = prepare_realtime(rt_priority)  # before rclpy's threads, which inherit it
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    return scheduling


def _stop_on_signals() -> list[int]:
    """A list that SIGINT and SIGTERM append to (the loops end when it is not empty)."""
    stopping: list[int] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, _frame: stopping.append(number))
    return stopping


def _echo_node(**kwargs: object):  # type: ignore[no-untyped-def]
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


def _wait_for_echo(executor, arm, state_pub, timeout_s: float = 30.0) -> None:  # type: ignore[no-untyped-def]
    """Spin until the echo subscribes to the states and publishes commands."""
    deadline = time.monotonic() + timeout_s
    while state_pub.get_subscription_count() < 1 or arm.count_publishers(COMMAND_TOPIC) < 1:
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise SystemExit(f"pingpong: the echo did not appear within {timeout_s:g} s")


def run_echo(rt_priority: int) -> int:
    """Answer every state with a command carrying its stamp; until SIGINT or SIGTERM."""
    _start_ros(rt_priority)
    import rclpy

    from etilc_ros.nodes.common import make_executor, quiet_garbage_collector

    stopping = _stop_on_signals()
    node = _echo_node()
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


def run_arm(ticks: int, rt_priority: int, out: Path) -> int:
    """Publish `ticks` counted states at 1 kHz (after a warm-up), count as the simulator does."""
    scheduling = _start_ros(rt_priority)
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from etilc_msgs_py.convert import set_stamp, stamp_to_ns
    from etilc_msgs_py.qos import LOOP_QOS
    from etilc_ros.metrics import LoopStatistics
    from etilc_ros.nodes.common import make_executor, quiet_garbage_collector
    from etilc_ros.nodes.sim import pace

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
    _wait_for_echo(executor, node, pub)
    quiet_garbage_collector()

    stats = LoopStatistics()
    clock = node.get_clock()
    total = WARMUP_TICKS + ticks + DRAIN_TICKS
    loop = {"index": 0, "base": 0, "stamp": 0}
    counted: list[int] = []  # stamps of the counted states

    def on_tick() -> None:
        now_ns = clock.now().nanoseconds
        if loop["index"] == 0:
            loop["base"] = now_ns - PERIOD_NS
        index = loop["index"] + 1
        behind_ns = now_ns - (loop["base"] + index * PERIOD_NS)
        if behind_ns >= PERIOD_NS:  # a stall past a whole period: the steps it missed are late
            index += behind_ns // PERIOD_NS
        steps = index - loop["index"]
        if WARMUP_TICKS < index <= WARMUP_TICKS + ticks:
            on_time = answered[0] == loop["stamp"]
            for step in range(min(steps, WARMUP_TICKS + ticks + 1 - index)):
                stats.step(on_time and step == 0)
        loop["index"] = index
        stamp = loop["base"] + index * PERIOD_NS
        loop["stamp"] = stamp
        set_stamp(state.header.stamp, stamp)
        state.position = [0.0, 0.0]
        state.velocity = [0.0, 0.0]
        state.effort = [0.0, 0.0]
        sent[stamp] = time.monotonic()
        if WARMUP_TICKS <= index < WARMUP_TICKS + ticks:
            counted.append(stamp)
        pub.publish(state)

    try:
        pace(executor, PERIOD_NS * 1e-9, on_tick, lambda: loop["index"] >= total)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    for stamp in counted:
        if stamp in latency:
            stats.answer(latency[stamp])
        else:
            stats.unanswered += 1
    figures = {**stats.as_dict(), "scheduling": scheduling}
    out.write_text(json.dumps(figures) + "\n")
    return 0


def run_lockstep(samples: int, clock: bool, role: str, out: Path) -> int:
    """The lockstep floor: `role` is `both` (arm and echo in this process), `arm` or `echo`."""
    _start_ros(0)
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from etilc_msgs_py.convert import set_stamp, stamp_to_ns
    from etilc_msgs_py.qos import CLOCK_QOS, LOOP_QOS
    from etilc_ros.nodes.common import make_executor, quiet_garbage_collector

    stopping = _stop_on_signals()
    executor = make_executor()
    nodes = []
    if role in ("both", "echo"):
        nodes.append(_echo_node(parameter_overrides=[Parameter("use_sim_time", value=clock)]))
    figures: dict[str, object] = {}
    if role in ("both", "arm"):
        arm = Node("etilc_pingpong_arm")
        state = JointState(name=list(JOINTS))
        state_pub = arm.create_publisher(JointState, STATE_TOPIC, LOOP_QOS)
        clock_pub = arm.create_publisher(Clock, "/clock", CLOCK_QOS) if clock else None
        clock_msg = Clock()
        loop = {"stamp": 1_000_000_000, "done": 0, "sent": 0.0, "resent": 0}

        def send() -> None:
            if clock_pub is not None:
                set_stamp(clock_msg.clock, loop["stamp"])
                clock_pub.publish(clock_msg)
            set_stamp(state.header.stamp, loop["stamp"])
            state.position = [0.0, 0.0]
            state.velocity = [0.0, 0.0]
            state.effort = [0.0, 0.0]
            loop["sent"] = time.monotonic()
            state_pub.publish(state)

        def on_reply(msg: JointState) -> None:
            if stamp_to_ns(msg.header.stamp) != loop["stamp"]:
                return
            loop["done"] += 1
            loop["stamp"] += PERIOD_NS
            send()

        arm.create_subscription(JointState, COMMAND_TOPIC, on_reply, LOOP_QOS)
        nodes.append(arm)
    for node in nodes:
        executor.add_node(node)
    try:
        if role == "echo":
            while rclpy.ok() and not stopping:
                executor.spin_once(timeout_sec=0.1)
            return 0
        _wait_for_echo(executor, arm, state_pub)
        quiet_garbage_collector()
        total = WARMUP_TICKS + samples
        send()
        started = 0.0
        while rclpy.ok() and loop["done"] < total:
            executor.spin_once(timeout_sec=0.02)
            if loop["done"] == WARMUP_TICKS and not started:
                started = time.perf_counter()
            if time.monotonic() - loop["sent"] > 0.02:  # lost (best effort): the same state again
                loop["resent"] += 1
                send()
        wall = time.perf_counter() - started
        figures = {"samples": samples, "us_per_round_trip": wall / samples * 1e6, "resent": loop["resent"],
                   "clock": clock, "role": role}
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    out.write_text(json.dumps(figures) + "\n")
    return 0


def run_lockstep_floor(samples: int, clock: bool, in_process: bool, domain: int | None = None) -> dict[str, object]:
    """The lockstep round trip with no work: microseconds per sample, in one process or two."""
    domain = pick_domain() if domain is None else domain
    env = ros_env(domain)
    me = [sys.executable, str(Path(__file__).resolve())]
    flags = ["--samples", str(samples), *(["--clock"] if clock else [])]
    with contextlib.ExitStack() as stack:
        out = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="etilc-pingpong-"))) / "arm.json"
        if not in_process:
            echo = subprocess.Popen([*me, "--role", "lockstep-echo", *flags, "--out", str(out) + ".echo"], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            stack.callback(_end, echo)
        arm = subprocess.Popen([*me, "--role", "lockstep-both" if in_process else "lockstep-arm", *flags, "--out",
                                str(out)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        stack.callback(_end, arm)
        try:
            _, err = arm.communicate(timeout=60.0 + samples * 1e-3)
        except subprocess.TimeoutExpired:
            raise SystemExit("pingpong: the lockstep arm did not finish in time") from None
        if arm.returncode != 0 or not out.exists():
            raise SystemExit(f"pingpong: the lockstep arm failed ({arm.returncode}): {err.decode(errors='replace')[-2000:]}")
        return json.loads(out.read_text())


# -- the parent: both processes on one domain, ended by PID ----------------------------------
def _end(process: subprocess.Popen[bytes], grace_s: float = 5.0) -> None:
    for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGKILL, 5.0)):
        if process.poll() is not None:
            return
        os.kill(process.pid, sig)
        try:
            process.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            pass


@contextlib.contextmanager
def busy_processes(n: int) -> Iterator[list[int]]:
    """N processes spinning on the CPU at normal priority, ended by PID on exit."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield [p.pid for p in hogs]
    finally:
        for p in hogs:
            _end(p, grace_s=1.0)


def run_floor(ticks: int, rt_priority: int = 40, domain: int | None = None, *,
              hosts: tuple[list[str], list[str]] = ([], []), env_extra: dict[str, str] | None = None
              ) -> dict[str, object]:
    """One bare round trip of `ticks` counted samples; its `LoopStatistics` as a dict. `hosts`
    prefixes the arm's and the echo's command lines (e.g. `ip netns exec NS`: two hosts)."""
    domain = pick_domain() if domain is None else domain
    env = {**ros_env(domain), **(env_extra or {})}
    me = [sys.executable, str(Path(__file__).resolve())]
    with contextlib.ExitStack() as stack:
        out = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="etilc-pingpong-"))) / "arm.json"
        echo = subprocess.Popen([*hosts[1], *me, "--role", "echo", "--rt-priority", str(rt_priority)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        stack.callback(_end, echo)
        arm = subprocess.Popen([*hosts[0], *me, "--role", "arm", "--rt-priority", str(rt_priority), "--ticks",
                                str(ticks), "--out", str(out)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        stack.callback(_end, arm)
        try:
            _, err = arm.communicate(timeout=60.0 + 2.0 * ticks * PERIOD_NS * 1e-9)
        except subprocess.TimeoutExpired:
            raise SystemExit("pingpong: the arm did not finish in time") from None
        if arm.returncode != 0 or not out.exists():
            raise SystemExit(f"pingpong: the arm failed ({arm.returncode}): {err.decode(errors='replace')[-2000:]}")
        figures = json.loads(out.read_text())
    return {**figures, "domain": domain}


def describe(figures: dict[str, object]) -> str:
    ticks, late = int(figures["ticks"]), int(figures["late"])  # type: ignore[call-overload]
    return (f"late {late} of {ticks} = {100 * late / max(ticks, 1):.3f} %, unanswered {figures['unanswered']}, "
            f"latency p50 {float(figures['latency_p50_s']) * 1e3:.3f} ms, "  # type: ignore[arg-type]
            f"p99 {float(figures['latency_p99_s']) * 1e3:.3f} ms, max {float(figures['latency_max_s']) * 1e3:.3f} ms")  # type: ignore[arg-type]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=20000, help="counted round trips (default 20000: 20 s)")
    parser.add_argument("--rt-priority", type=int, default=40, help="SCHED_FIFO priority of both (0: normal)")
    parser.add_argument("--load", type=int, default=0, help="busy processes at normal priority beside it")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument("--lockstep", action="store_true", help="the lockstep floor (no pacing), in one process and two")
    parser.add_argument("--clock", action="store_true", help="with --lockstep: /clock before each state, taken by the echo")
    parser.add_argument("--samples", type=int, default=20000, help="with --lockstep: round trips (default 20000)")
    parser.add_argument("--role", choices=("arm", "echo", "lockstep-both", "lockstep-arm", "lockstep-echo"),
                        help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "echo":
        return run_echo(args.rt_priority)
    if args.role == "arm":
        return run_arm(args.ticks, args.rt_priority, Path(args.out))
    if args.role is not None:
        return run_lockstep(args.samples, args.clock, args.role.split("-")[1], Path(args.out))
    if args.lockstep:
        for in_process in (True, False):
            figures = run_lockstep_floor(args.samples, args.clock, in_process)
            print(f"{time.strftime('%Y-%m-%d %H:%M')}  lockstep round trip, {'one process' if in_process else 'two processes'}, "
                  f"{'with' if args.clock else 'without'} /clock: {figures['us_per_round_trip']:.1f} us per sample "
                  f"({figures['samples']} samples, {figures['resent']} sent again)")
        return 0
    with busy_processes(args.load):
        figures = run_floor(args.ticks, args.rt_priority)
    print(f"{time.strftime('%Y-%m-%d %H:%M')}  bare round trip, {args.ticks} ticks, rt-priority {args.rt_priority}, "
          f"load {args.load} ({figures['scheduling']}): {describe(figures)}")
    if args.json:
        Path(args.json).write_text(json.dumps({**figures, "load": args.load}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
