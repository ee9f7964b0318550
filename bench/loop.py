"""The 1 kHz loop through ROS 2, as a user starts it (`etilc launch`), against its targets.

- realtime, multi-process (the target's case) and in-process, >= 10 iterations: late-command
  fraction and the latency from a state's publication to the arrival of the command answering
  it (p50 / p99 / max); targets: late <= 0.1 %, p99 < 0.8 ms.
- lockstep, multi-process and in-process: wall time per simulated second (median over the
  iterations, reset included), beside the offline core's; target: in-process >= 5x real time.

Each run gets its own ROS_DOMAIN_ID and stays on this host. Quote medians and ratios: the
machine is shared and noisy.
Run: `.venv/bin/python bench/loop.py [--iterations N] [--lockstep-iterations M]`.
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

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from etilc_ros.config import load_config  # noqa: E402
from etilc_ros.experiment import OfflineExperiment  # noqa: E402

CONFIG = str(REPO / "config" / "paper.yaml")


def launch(mode: str, iterations: int, *, in_process: bool = False, extra: list[str] | None = None) -> dict:
    """Run `etilc launch` in a subprocess; return its JSON summary."""
    domain = random.randrange(150, 230)
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "summary.json"
        argv = [sys.executable, "-m", "etilc_ros.cli", "launch", "--config", CONFIG, "--mode", mode,
                "--iterations", str(iterations), "--domain-id", str(domain), "--json", str(summary), *(extra or [])]
        if in_process:
            argv.append("--in-process")
        env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)}
        done = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True,
                              timeout=120 + 30 * iterations)
        if done.returncode != 0:
            raise SystemExit(f"etilc launch failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
        return json.loads(summary.read_text())


def realtime_figures(data: dict) -> dict[str, float]:
    loops = [it["loop"] for it in data["iterations"]]
    ticks = sum(loop["ticks"] for loop in loops)
    late = sum(loop["late"] for loop in loops)
    return {
        "iterations": len(loops),
        "ticks": ticks,
        "late": late,
        "late_fraction": late / ticks,
        "stale": sum(loop["stale"] for loop in loops),
        "watchdog": sum(loop["watchdog"] for loop in loops),
        "latency_p50_ms": statistics.median(loop["latency_p50_s"] for loop in loops) * 1e3,
        "latency_p99_ms": statistics.median(loop["latency_p99_s"] for loop in loops) * 1e3,
        "latency_max_ms": max(loop["latency_max_s"] for loop in loops) * 1e3,
    }


def wall_per_sim_second(data: dict, period_s: float) -> float:
    return statistics.median(it["wall_s"] for it in data["iterations"][1:] or data["iterations"]) / period_s


def offline_wall_per_sim_second(iterations: int) -> float:
    config = load_config([CONFIG])
    experiment = OfflineExperiment(config)
    walls = []
    for _ in range(iterations):
        start = time.perf_counter()
        experiment.run_iteration()
        walls.append(time.perf_counter() - start)
    return statistics.median(walls) / config.shared.grid.period_s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=10, help="realtime iterations (default 10)")
    parser.add_argument("--lockstep-iterations", type=int, default=5, help="lockstep iterations (default 5)")
    parser.add_argument("--rt-priority", default="40", help="passed to etilc launch (0: normal scheduling)")
    args = parser.parse_args()
    period = load_config([CONFIG]).shared.grid.period_s

    for in_process in (False, True):
        where = "in-process" if in_process else "multi-process"
        print(f"realtime, {where}, {args.iterations} iterations (rt-priority {args.rt_priority}) ...", flush=True)
        rt = realtime_figures(launch("realtime", args.iterations, in_process=in_process,
                                     extra=["--rt-priority", args.rt_priority]))
        print(f"  late commands    {rt['late']} of {rt['ticks']} ticks = {100 * rt['late_fraction']:.3f} %  "
              f"(target <= 0.1 %)   stale {rt['stale']}, watchdog {rt['watchdog']}")
        print(f"  latency          p50 {rt['latency_p50_ms']:.3f} ms, p99 {rt['latency_p99_ms']:.3f} ms "
              f"(target < 0.8 ms), max {rt['latency_max_ms']:.3f} ms  (medians over iterations)")

    n = args.lockstep_iterations
    print(f"lockstep, {n} iterations each ...", flush=True)
    multi = wall_per_sim_second(launch("lockstep", n), period)
    single = wall_per_sim_second(launch("lockstep", n, in_process=True), period)
    offline = offline_wall_per_sim_second(n)
    for name, value in (("multi-process", multi), ("in-process", single), ("offline core", offline)):
        print(f"  {name:<14} {value:7.3f} s wall per simulated s = {1 / value:6.2f}x real time")
    print(f"  in-process target >= 5x real time: {'met' if 1 / single >= 5 else 'NOT met'}; "
          f"in-process / offline wall ratio {single / offline:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
