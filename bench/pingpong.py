"""The floor of the 1 kHz loop: a bare rclpy round trip between two processes, no work at all.

    .venv/bin/python bench/pingpong.py [--ticks 20000] [--rt-priority 40] [--load N] [--json PATH]

The measurement is `etilc_ros.floor.run_floor`, the same code `etilc launch` runs for a few
seconds before a realtime trial (its docstring has the two processes: an *arm* paced by the
simulator's own loop, an *echo* answering with the state's stamp; the stack's QoS, executor,
`SCHED_FIFO` priority and garbage-collector settings; the simulator's `LoopStatistics`).
`--load N` runs N busy processes at normal priority beside it (what SCHED_FIFO buys).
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
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from etilc_ros import floor  # noqa: E402
from etilc_ros.floor import COMMAND_TOPIC, STATE_TOPIC, JOINTS, echo_node, start_ros, stop_on_signals, wait_for_echo  # noqa: E402

PERIOD_NS = 1_000_000
WARMUP_TICKS = floor.warmup_ticks(1e9 / PERIOD_NS)
RATE_HZ = 1e9 / PERIOD_NS


def ros_env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def pick_domain() -> int:
    return random.randrange(200, 233)


# -- the lockstep floor (the realtime floor's processes are in etilc_ros/floor.py) -------------
def run_lockstep(samples: int, clock: bool, role: str, out: Path) -> int:
    """The lockstep floor: `role` is `both` (arm and echo in this process), `arm` or `echo`."""
    start_ros(0)
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from etilc_msgs_py.convert import set_stamp, stamp_to_ns
    from etilc_msgs_py.qos import CLOCK_QOS, LOOP_QOS
    from etilc_ros.nodes.common import make_executor, quiet_garbage_collector

    stopping = stop_on_signals()
    executor = make_executor()
    nodes = []
    if role in ("both", "echo"):
        nodes.append(echo_node(parameter_overrides=[Parameter("use_sim_time", value=clock)]))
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
        wait_for_echo(executor, arm, state_pub)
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
            stack.callback(floor.end_process, echo)
        arm = subprocess.Popen([*me, "--role", "lockstep-both" if in_process else "lockstep-arm", *flags, "--out",
                                str(out)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        stack.callback(floor.end_process, arm)
        try:
            _, err = arm.communicate(timeout=60.0 + samples * 1e-3)
        except subprocess.TimeoutExpired:
            raise SystemExit("pingpong: the lockstep arm did not finish in time") from None
        if arm.returncode != 0 or not out.exists():
            raise SystemExit(f"pingpong: the lockstep arm failed ({arm.returncode}): {err.decode(errors='replace')[-2000:]}")
        return json.loads(out.read_text())


# -- the parent: both processes on one domain, ended by PID ----------------------------------
@contextlib.contextmanager
def busy_processes(n: int) -> Iterator[list[int]]:
    """N processes spinning on the CPU at normal priority, ended by PID on exit."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield [p.pid for p in hogs]
    finally:
        for p in hogs:
            floor.end_process(p, grace_s=1.0)


def run_floor(ticks: int, rt_priority: int = 40, domain: int | None = None, *,
              hosts: tuple[list[str], list[str]] = ([], []), env_extra: dict[str, str] | None = None
              ) -> dict[str, object]:
    """One bare round trip of `ticks` counted samples at 1 kHz on its own domain (`etilc_ros.floor.run_floor`);
    its `LoopStatistics` as a dict. `hosts` prefixes the arm's and the echo's command lines (e.g. `ip netns
    exec NS`: two hosts)."""
    domain = pick_domain() if domain is None else domain
    env = {**ros_env(domain), **(env_extra or {})}
    return {**floor.run_floor(ticks, RATE_HZ, rt_priority, env, hosts=hosts), "domain": domain}


def describe(figures: dict[str, object]) -> str:
    measured = floor.FloorFigures.from_dict(figures)
    return (f"late {measured.late} of {measured.ticks} = {100 * measured.late_fraction:.3f} %, "
            f"unanswered {measured.unanswered}, longest late run {measured.late_run_max}, "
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
    parser.add_argument("--role", choices=("lockstep-both", "lockstep-arm", "lockstep-echo"),
                        help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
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
