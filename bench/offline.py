"""Wall time per simulated millisecond of the offline loop, per law, against the 50 us/tick target.

For each law, one trial of the paper's experiment (T = 5 s at 1 kHz: 5001 ticks) is timed
`--repeat` times and the median is reported (and the best trial, the least disturbed by
other load on the machine), split three ways:

  loop   the whole tick of `OfflineExperiment.run_iteration`: law update, divergence check,
         metrics, plant step (RK4 with the torque held)
  plant  `ArmSimulation.step` alone, replaying the torques of a recorded trial
  law    `LearningLaw.update` alone, replaying the states of a recorded trial

Run: `.venv/bin/python bench/offline.py` (or `make bench`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from etilc_ros.config import load_config  # noqa: E402
from etilc_ros.experiment import OfflineExperiment  # noqa: E402
from etilc_ros.laws import LAW_NAMES  # noqa: E402

TARGET_US = 50.0


def median_us_per_tick(samples: list[float], ticks: int) -> float:
    return statistics.median(samples) / ticks * 1e6


def best_us_per_tick(samples: list[float], ticks: int) -> float:
    return min(samples) / ticks * 1e6


def bench_law(config_paths: list[str], law: str, repeat: int) -> dict[str, float]:
    config = load_config(config_paths)
    grid = config.shared.grid
    dt, ticks = grid.dt_s, grid.n_samples

    # the whole loop, iterations 0, 1, ... of one experiment
    loop = []
    experiment = OfflineExperiment(config, law=law)
    for _ in range(repeat):
        start = time.perf_counter()
        experiment.run_iteration()
        loop.append(time.perf_counter() - start)

    # one recorded trial to replay
    recorded = OfflineExperiment(config, law=law)
    result = recorded.run_iteration(keep_trace=True)
    trace = result.trace
    assert trace is not None
    q, dq, tau = [list(a) for a in (trace.q, trace.dq, trace.tau)]
    times = [j * dt for j in range(ticks)]

    plant = []
    sim = recorded.sim
    for _ in range(repeat):
        sim.reset(result.q0, result.dq0)
        start = time.perf_counter()
        for j in range(ticks - 1):
            sim.step(tau[j])
        plant.append(time.perf_counter() - start)

    law_only = []
    controller = recorded.law  # the memory of iteration 0; abort keeps it for every repetition
    for _ in range(repeat):
        controller.start_iteration(result.q0, result.dq0)
        start = time.perf_counter()
        for j in range(ticks):
            controller.update(times[j], dt, q[j], dq[j])
        law_only.append(time.perf_counter() - start)
        controller.abort_iteration()

    return {
        "loop_us": median_us_per_tick(loop, ticks),
        "loop_best_us": best_us_per_tick(loop, ticks),
        "plant_us": median_us_per_tick(plant, ticks),
        "law_us": median_us_per_tick(law_only, ticks),
        "ticks": ticks,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", action="append", metavar="YAML", help="parameter files (default: config/paper.yaml)")
    parser.add_argument("--law", action="append", choices=LAW_NAMES, help="laws to time (default: all four)")
    parser.add_argument("--repeat", type=int, default=5, help="trials per measurement; the median is reported")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = parser.parse_args(argv)
    paths = args.config or [str(REPO / "config" / "paper.yaml")]
    laws = args.law or list(LAW_NAMES)

    print(f"offline loop, {args.repeat} trials each, median; target {TARGET_US:g} us per tick (1 ms simulated)")
    print(f"{'law':<10} {'loop us/tick':>12} {'x target':>9} {'best':>6} {'plant us':>9} {'law us':>8}")
    figures = {}
    for law in laws:
        f = bench_law(paths, law, args.repeat)
        figures[law] = {**f, "ratio_to_target": f["loop_us"] / TARGET_US}
        print(f"{law:<10} {f['loop_us']:>12.1f} {f['loop_us'] / TARGET_US:>9.2f} {f['loop_best_us']:>6.1f} "
              f"{f['plant_us']:>9.1f} "
              f"{f['law_us']:>8.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"target_us": TARGET_US, "laws": figures}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
