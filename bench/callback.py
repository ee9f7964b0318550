"""The controller's per-sample path without the transport: its state callback driven by hand.

    .venv/bin/python bench/callback.py [--baseline 25d9b61] [--rounds 3] [--config config/paper.yaml ...]

One process, one `ControllerNode` (its own ROS domain in 200..232, nothing else on it), fed the
states of a recorded offline trial as `sensor_msgs/JointState` messages stamped now, one
iteration after another (a tree whose subscription is raw, `on_state_bytes`, gets each state
as its CDR bytes, packed before the clock starts). Timed from outside, so that any revision can be timed the same way:
the whole callback, the law's `update` inside it, and the `publish` call inside it (no subscriber:
the transport's share is the floor's, `bench/pingpong.py`); "outside the law" is the callback
minus those two: conversion, checks, clip, the command's fields, the bookkeeping after publish.
With this tree the controller's own `compute` (state in -> command ready to publish) is printed
too. Medians over all samples of `--rounds` rounds, each round of every tree in turn.

Issue 11's target: the controller's compute <= 1.2x the law's own cost per sample.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
TREE = Path(os.environ.get("ETILC_BENCH_TREE", HERE))
sys.path.insert(0, str(TREE))
CONFIGS = ("config/paper.yaml", "config/panda.yaml")


def measure(config_path: str, iterations: int) -> dict[str, float]:
    """In this process: the callback's figures for the code on sys.path (µs, medians)."""
    import gc

    import rclpy
    from sensor_msgs.msg import JointState

    from etilc_msgs_py.convert import set_stamp
    from etilc_ros.config import load_config
    from etilc_ros.experiment import OfflineExperiment
    from etilc_ros.nodes.controller import ControllerNode

    config = load_config([config_path])
    trace = OfflineExperiment(config).run_iteration(keep_trace=True).trace
    assert trace is not None
    names = list(config.shared.joint_names)
    messages = []
    for j in range(len(trace.times)):
        msg = JointState(name=names)
        msg.position = [float(x) for x in trace.q[j]]
        msg.velocity = [float(x) for x in trace.dq[j]]
        msg.effort = [0.0] * len(names)
        messages.append(msg)
    rclpy.init(args=["--ros-args", "--params-file", config_path])
    node = ControllerNode()
    gc.collect()
    gc.freeze()
    clock = time.perf_counter
    law_s: list[float] = []
    publish_s: list[float] = []
    update, publish = node.law.update, node.command_pub.publish

    def timed_update(*args):  # type: ignore[no-untyped-def]
        start = clock()
        out = update(*args)
        law_s.append(clock() - start)
        return out

    def timed_publish(msg):  # type: ignore[no-untyped-def]
        start = clock()
        publish(msg)
        publish_s.append(clock() - start)

    raw_writer = None
    if hasattr(node, "on_state_bytes"):
        from etilc_msgs_py.wire import JointStateWriter

        raw_writer = JointStateWriter(names, (len(names),) * 3)
    node.law.update = timed_update  # type: ignore[method-assign]
    node.command_pub.publish = timed_publish  # type: ignore[method-assign]
    if hasattr(node, "publish_loop"):  # this tree publishes the command through this
        node.publish_loop = timed_publish
    callback_s: list[float] = []
    compute_s: list[float] = []
    outside: list[float] = []
    figures_law: list[float] = []
    figures_publish: list[float] = []
    for _ in range(iterations):
        (node.core if hasattr(node, "core") else node).phase = "armed"  # this tree: the core has the phase
        law_s.clear()
        publish_s.clear()
        whole = []
        for msg in messages:
            if raw_writer is not None:  # this tree takes the state's CDR bytes, as its subscription gives them
                raw = raw_writer.pack(time.time_ns(), msg.position, msg.velocity, msg.effort)
                start = clock()
                node.on_state_bytes(raw)
            else:
                set_stamp(msg.header.stamp, time.time_ns())
                start = clock()
                node.on_joint_state(msg)
            whole.append(clock() - start)
        # the first sample starts the iteration, the last ends it: not per-sample work
        callback_s += whole[1:-1]
        del law_s[0], law_s[-1], publish_s[0], publish_s[-1]
        outside += [c - w - p for c, w, p in zip(whole[1:-1], law_s, publish_s)]
        if hasattr(node.loop, "law_s"):  # this tree's compute: state in -> command ready (older ones include publish)
            compute_s += node.loop.compute_s[1:-1]
        figures_law += law_s
        figures_publish += publish_s
    node.destroy_node()
    rclpy.try_shutdown()
    us = 1e6
    return {
        "callback_us": statistics.median(callback_s) * us,
        "law_us": statistics.median(figures_law) * us,
        "publish_us": statistics.median(figures_publish) * us,
        "outside_us": statistics.median(outside) * us,
        "compute_us": statistics.median(compute_s) * us if compute_s else float("nan"),
    }


def run_in(tree: Path, config: str, iterations: int) -> dict[str, float]:
    domain = random.randrange(200, 233)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "figures.json"
        env = {**os.environ, "ETILC_BENCH_TREE": str(tree), "PYTHONPATH": str(tree), "ROS_DOMAIN_ID": str(domain),
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        subprocess.run([sys.executable, str(Path(__file__).resolve()), "--measure", str(tree / config), "--out", str(out),
                        "--iterations", str(iterations)], env=env, check=True, timeout=900,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return json.loads(out.read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", action="append", help="configs relative to the tree (default: paper and panda)")
    parser.add_argument("--baseline", metavar="REV", help="also time git revision REV, beside this tree")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=2, help="iterations per round (default 2)")
    parser.add_argument("--measure", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        Path(args.out).write_text(json.dumps(measure(args.measure, args.iterations)) + "\n")
        return 0
    sys.path.insert(0, str(HERE / "bench"))
    from offline import checkout

    configs = args.config or list(CONFIGS)
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"now": HERE}
        if args.baseline:
            trees = {"baseline": checkout(args.baseline, Path(tmp)), "now": HERE}
        runs: dict[tuple[str, str], list[dict[str, float]]] = {}
        for _ in range(args.rounds):
            for config in configs:
                for which, tree in trees.items():
                    runs.setdefault((config, which), []).append(run_in(tree, config, args.iterations))
    print(f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; controller callback driven by hand, medians of "
          f"{args.rounds} rounds, us per sample{'; baseline ' + args.baseline if args.baseline else ''}")
    print(f"{'config':<18} {'tree':<9} {'callback':>9} {'law':>7} {'publish':>8} {'outside':>8} {'compute':>8} "
          f"{'(callback-publish)/law':>23} {'compute/law':>12}")
    for (config, which), rows in runs.items():
        f = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
        print(f"{Path(config).name:<18} {which:<9} {f['callback_us']:>9.1f} {f['law_us']:>7.1f} {f['publish_us']:>8.1f} "
              f"{f['outside_us']:>8.1f} {f['compute_us']:>8.1f} {(f['callback_us'] - f['publish_us']) / f['law_us']:>23.2f} "
              f"{f['compute_us'] / f['law_us']:>12.2f}")
    print("target (issue 11): compute / law <= 1.2; compute = state in -> command ready to publish (this tree only)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
