"""Wall time of a vectorized sweep against one single run, measured in the same process.

The target of issue 12: `etilc sweep` over 2 gain values x 8 seeds x 10 iterations (16 trials)
in at most 3x the wall time of one 10-iteration run (`etilc offline`); of issue 20, the same for
the 7-joint Panda in at most 4x (`--config config/panda.yaml --iterations 5 --target 4`). Each repetition times,
in alternating order,

  single  one trial: `OfflineExperiment(config).run(10)` (what `etilc offline` runs)
  sweep   the 16 trials: `plan_sweep` + `run_sweep` (what `etilc sweep` runs, without writing files)

and the medians and the median of the per-repetition ratios are printed, both for wall time
(perf_counter) and for the CPU time of this process (process_time, less disturbed by other load
on a shared machine). `--cli` also times the two commands end to end as subprocesses (with the
interpreter's start-up and imports), as many times, alternating. The sweep's J_k are compared with the single runs' as a check.
Last, the share of the effort limiter in the sweep's time per sample: `clip_effort` on the batch's
(trials, joints) commands, timed alone, against the sweep's CPU time per sample of its batches.

Run: `.venv/bin/python bench/sweep.py [--law etilc] [--repeat 3] [--cli] [--config YAML --target RATIO]`.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from etilc_ros.config import load_config  # noqa: E402
from etilc_ros.control.limits import clip_effort  # noqa: E402
from etilc_ros.sweep import batches  # noqa: E402
from etilc_ros.experiment import OfflineExperiment  # noqa: E402
from etilc_ros.params import LAW_NAMES  # noqa: E402
from etilc_ros.sweep import plan_sweep, run_sweep  # noqa: E402

TARGET_RATIO = 3.0
# the swept key of each law: one of its gains, at its default and ten times it
SWEPT = {"etilc": "gains.gamma3=2,20", "robust": "gains.gamma3=2,20", "iteration_domain": "gains.gamma3=2,20",
         "time_domain": "gains.gamma3=2,20", "ptype": "ptype.learning_gain=0.9,0.5", "rectified": "rectified.gamma5=2,20",
         "pdtype": "pdtype.learning_d=[2,0.4],[4,0.8]", "qfiltered": "qfiltered.cutoff_hz=3,10"}


def timed(run) -> tuple[float, float, object]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = run()
    return time.perf_counter() - wall, time.process_time() - cpu, out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", action="append", metavar="YAML", help="parameter files (default: config/paper.yaml)")
    parser.add_argument("--law", choices=LAW_NAMES, default="etilc")
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--seeds", default="0-7")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions; medians are reported")
    parser.add_argument("--target", type=float, default=TARGET_RATIO,
                        help=f"the ratio printed as the target (default {TARGET_RATIO:g}, issue 12; the Panda's: 4, issue 20)")
    parser.add_argument("--cli", action="store_true", help="also time `etilc offline` and `etilc sweep` as processes")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = parser.parse_args(argv)
    paths = args.config or [str(REPO / "config" / "paper.yaml")]
    swept = SWEPT[args.law]
    config = load_config(paths, {"etilc_controller": {"law": args.law}})

    def single() -> list[float]:
        return [r.j for r in OfflineExperiment(config).run(args.iterations)]

    def sweep():
        plan = plan_sweep(paths, [swept], args.seeds, args.iterations, args.law)
        return plan, run_sweep(plan)

    print(f"law {args.law}: one {args.iterations}-iteration run against a sweep of --set {swept} x seeds {args.seeds}; "
          f"{args.repeat} repetitions, alternating")
    rows = []
    for r in range(args.repeat):
        pair = [("single", single), ("sweep", sweep)] if r % 2 == 0 else [("sweep", sweep), ("single", single)]
        got = {name: timed(run) for name, run in pair}
        rows.append(got)
        (sw, sc, _), (bw, bc, _) = got["single"], got["sweep"]
        print(f"  {r + 1}: single {sw:6.2f} s wall {sc:6.2f} s cpu | sweep {bw:6.2f} s wall {bc:6.2f} s cpu | "
              f"ratio wall {bw / sw:.2f} cpu {bc / sc:.2f}", flush=True)
    plan, trials = rows[-1]["sweep"][2]  # type: ignore[misc]
    n_trials = len(trials)
    med = {key: statistics.median(row[name][i] for row in rows) for key, name, i in (
        ("single_wall_s", "single", 0), ("single_cpu_s", "single", 1), ("sweep_wall_s", "sweep", 0),
        ("sweep_cpu_s", "sweep", 1))}
    ratio_wall = statistics.median(row["sweep"][0] / row["single"][0] for row in rows)
    ratio_cpu = statistics.median(row["sweep"][1] / row["single"][1] for row in rows)
    # the check: the sweep's trials at the config's own value of the swept key equal the single run
    base = [t for t in trials if t.seed == plan.seeds[0] and t.setting == plan.settings[0]][0]
    reference = OfflineExperiment(load_config(paths, {"etilc_controller": {"law": args.law}, plan.keys[0].section:
                                                      {plan.keys[0].name: plan.settings[0].as_dict()[plan.keys[0].name]}}),
                                  seed=plan.seeds[0]).run(args.iterations)
    gap = max(abs(a - b.j) for a, b in zip(base.j, reference))
    print(f"medians: single {med['single_wall_s']:.2f} s wall ({med['single_cpu_s']:.2f} cpu), "
          f"sweep of {n_trials} trials {med['sweep_wall_s']:.2f} s wall ({med['sweep_cpu_s']:.2f} cpu)")
    print(f"sweep / single: {ratio_wall:.2f} wall, {ratio_cpu:.2f} cpu (target <= {args.target:g}); "
          f"{n_trials / ratio_wall:.1f} trials per single-run time; max |J_k sweep - J_k single| = {gap:.2e}")
    # the limiter: one call per sample per batch, on (trials of the batch, joints)
    shared = config.shared
    n_batch_samples = sum(args.iterations * shared.grid.n_ticks for _ in batches(plan))
    tau = np.full((max(len(g) for g in batches(plan)), len(shared.joint_names)), 0.5)
    calls = 20000
    limit, cut = np.asarray(shared.limits.effort_nm), np.empty(tau.shape, dtype=bool)
    rate_step = np.array(shared.limits.rate_nm_per_s * shared.grid.dt_s)
    limiter_s = min(timeit.repeat(lambda: np.not_equal(clip_effort(tau, tau, limit, rate_step), tau, out=cut),
                                  number=calls, repeat=3)) / calls
    per_sample_s = med["sweep_cpu_s"] / n_batch_samples
    print(f"limiter: {limiter_s * 1e6:.1f} us per call of clip_effort and its comparison on {tau.shape}, "
          f"{100 * limiter_s / per_sample_s:.1f} % of the sweep's {per_sample_s * 1e6:.0f} us (cpu) per sample of a batch")
    figures = {"law": args.law, "set": swept, "seeds": args.seeds, "iterations": args.iterations, "trials": n_trials,
               **med, "ratio_wall": ratio_wall, "ratio_cpu": ratio_cpu, "max_j_gap": gap, "limiter_s": limiter_s,
               "sweep_cpu_per_sample_s": per_sample_s}
    if args.cli:
        etilc = [sys.executable, "-m", "etilc_ros.cli"]
        cfg = [a for p in paths for a in ("--config", p)]
        with tempfile.TemporaryDirectory() as tmp:
            commands = {
                "offline": etilc + ["offline", *cfg, "--law", args.law, "--iterations", str(args.iterations),
                                    "--json", f"{tmp}/offline.json"],
                "sweep": etilc + ["sweep", *cfg, "--law", args.law, "--set", swept, "--seeds", args.seeds,
                                  "--iterations", str(args.iterations), "--json", f"{tmp}/sweep.json"],
            }
            times: dict[str, list[float]] = {"offline": [], "sweep": []}
            for r in range(args.repeat):
                for name in (("offline", "sweep") if r % 2 == 0 else ("sweep", "offline")):
                    start = time.perf_counter()
                    subprocess.run(commands[name], check=True, capture_output=True, cwd=REPO,
                                   env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
                    times[name].append(time.perf_counter() - start)
        wall = {name: statistics.median(values) for name, values in times.items()}
        ratio = statistics.median(s / o for s, o in zip(times["sweep"], times["offline"]))
        print(f"end to end (processes, start-up and imports included), medians of {args.repeat}: etilc offline "
              f"{wall['offline']:.2f} s, etilc sweep {wall['sweep']:.2f} s, ratio {ratio:.2f}")
        figures.update({"cli_offline_s": wall["offline"], "cli_sweep_s": wall["sweep"], "cli_ratio": ratio})
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
