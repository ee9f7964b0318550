"""Wall time per simulated millisecond of the offline loop, per law, against the 50 us/tick target.

For each law, one trial of the paper's experiment (T = 5 s at 1 kHz: 5001 ticks) is timed
`--repeat` times and the median is reported (and the best trial, the least disturbed by
other load on the machine), split three ways:

  loop   the whole tick of `OfflineExperiment.run_iteration`: law update, divergence check,
         metrics, plant step (RK4 with the torque held)
  plant  `ArmSimulation.step` alone, replaying the torques of a recorded trial
  law    `LearningLaw.update` alone, replaying the states of a recorded trial

Then the same etilc figures for the paper's 2-joint arm (config/paper.yaml) beside the 7-joint
Panda (config/panda.yaml), with their ratio (issue 10's target: the 7-joint law within 5x the
2-joint one), and what Pinocchio's C++ alone takes for the run-time path on the Panda: ABA four
times (one RK4 tick) and the Slotine-Li regressor by polarization, two
`computeJointTorqueRegressor` calls and a Jacobian (see docs/n_joint_dynamics.md).

`--baseline REV` measures the same figures for the code of git revision REV (checked out into a
temporary directory, timed by this same script in a subprocess, interleaved with this tree's
runs) and prints them beside this tree's with the ratio: the old path's timing stays in the
output, not in the code. Machines differ about 3x, so only a baseline measured in the same run
is a yardstick.

Run: `.venv/bin/python bench/offline.py [--baseline 25d9b61]` (or `make bench`); `--joints-only`
for the second table.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
REPO = Path(os.environ.get("ETILC_BENCH_TREE", HERE))  # the code timed (a baseline's checkout in the subprocess)
sys.path.insert(0, str(REPO))

from etilc_ros.config import load_config  # noqa: E402
from etilc_ros.experiment import OfflineExperiment  # noqa: E402
from etilc_ros.laws import LAW_NAMES  # noqa: E402

TARGET_US = 50.0
# `--clock cpu` times the process's CPU time instead of the wall clock: on a machine shared with
# other work the wall clock also counts the time this process waited for a core; CPU time does not
# (it still counts cache and memory contention). The subprocess timing a baseline inherits it.
CLOCK = time.process_time if os.environ.get("ETILC_BENCH_CLOCK") == "cpu" else time.perf_counter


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
        start = CLOCK()
        experiment.run_iteration()
        loop.append(CLOCK() - start)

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
        start = CLOCK()
        for j in range(ticks - 1):
            sim.step(tau[j])
        plant.append(CLOCK() - start)

    law_only = []
    controller = recorded.law  # the memory of iteration 0; abort keeps it for every repetition
    for _ in range(repeat):
        controller.start_iteration(result.q0, result.dq0)
        start = CLOCK()
        for j in range(ticks):
            controller.update(times[j], dt, q[j], dq[j])
        law_only.append(CLOCK() - start)
        controller.abort_iteration()

    return {
        "loop_us": median_us_per_tick(loop, ticks),
        "loop_best_us": best_us_per_tick(loop, ticks),
        "plant_us": median_us_per_tick(plant, ticks),
        "law_us": median_us_per_tick(law_only, ticks),
        "ticks": ticks,
    }


def bench_pinocchio(repeat: int) -> dict[str, float] | None:
    """Pinocchio's C++ alone per tick for the Panda: the plant (4 ABA) and the regressor (2 joint torque
    regressors and a Jacobian), the floor of the run-time path."""
    try:
        import numpy as np
        import pinocchio as pin
    except ImportError:
        return None
    model = pin.buildModelFromUrdf(str(REPO / "etilc_sim" / "data" / "panda.urdf"))
    data = model.createData()
    rng = np.random.default_rng(0)
    q, dq, db, ddb, tau = (rng.normal(size=7) for _ in range(5))
    zero = np.zeros(7)
    ticks = 2000

    def plant() -> None:
        for _ in range(4):
            pin.aba(model, data, q, dq, tau)

    def regressor() -> None:  # as etilc_sim/pinocchio_backend.py: two regressors and a Jacobian
        pin.computeJointTorqueRegressor(model, data, q, dq + db, 4.0 * ddb)
        pin.computeJointTorqueRegressor(model, data, q, dq - db, zero)
        pin.computeJointJacobian(model, data, q, 7)

    figures = {}
    for name, f in (("plant_us", plant), ("regressor_us", regressor)):
        samples = []
        for _ in range(repeat):
            start = CLOCK()
            for _ in range(ticks):
                f()
            samples.append(CLOCK() - start)
        figures[name] = median_us_per_tick(samples, ticks)
    return figures


def bench_joints(repeat: int) -> dict[str, object]:
    rows = {}
    for name, path in (("2 joints (paper.yaml)", REPO / "config" / "paper.yaml"),
                       ("7 joints (panda.yaml)", REPO / "config" / "panda.yaml")):
        rows[name] = bench_law([str(path)], "etilc", repeat)
    two, seven = rows.values()
    print(f"\netilc, per tick (median of {repeat} trials)")
    print(f"{'arm':<22} {'loop us':>9} {'plant us':>9} {'law us':>8}")
    for name, f in rows.items():
        print(f"{name:<22} {f['loop_us']:>9.1f} {f['plant_us']:>9.1f} {f['law_us']:>8.1f}")
    print(f"{'ratio 7 / 2':<22} {seven['loop_us'] / two['loop_us']:>9.2f} {seven['plant_us'] / two['plant_us']:>9.2f} "
          f"{seven['law_us'] / two['law_us']:>8.2f}   (target: law ratio <= 5)")
    pin_figures = bench_pinocchio(repeat)
    if pin_figures is not None:
        print(f"Pinocchio, 7 joints: plant (4 ABA) {pin_figures['plant_us']:.1f} us/tick, "
              f"Slotine-Li regressor (2 joint torque regressors, a Jacobian) {pin_figures['regressor_us']:.1f} us/tick")
    return {"arms": rows, "pinocchio": pin_figures}


def checkout(rev: str, into: Path) -> Path:
    """The tree of git revision `rev` of this repository, extracted under `into`."""
    archive = subprocess.run(["git", "-C", str(HERE), "archive", "--format=tar", rev], check=True,
                             capture_output=True, timeout=60).stdout
    tree = into / rev
    tree.mkdir(parents=True)
    tar_path = into / "tree.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(tree, filter="data")
    return tree


def measure_in(tree: Path, argv: list[str]) -> dict:
    """This script's `--measure` figures for the code in `tree`, in a subprocess."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "figures.json"
        env = {**os.environ, "ETILC_BENCH_TREE": str(tree), "PYTHONPATH": str(tree)}
        subprocess.run([sys.executable, str(Path(__file__).resolve()), "--measure", str(out), *argv], env=env,
                       check=True, timeout=3600, stdout=subprocess.DEVNULL)
        return json.loads(out.read_text())


def measure(paths: list[str], laws: list[str], repeat: int, joints: bool) -> dict:
    figures = {"laws": {law: bench_law(paths, law, repeat) for law in laws}}
    if joints:
        figures["arms"] = {name: bench_law([str(REPO / "config" / yaml)], "etilc", repeat) for name, yaml in ARMS}
    return figures


ARMS = (("2 joints (paper.yaml)", "paper.yaml"), ("7 joints (panda.yaml)", "panda.yaml"))


def compare(args: argparse.Namespace, paths: list[str], laws: list[str]) -> int:
    """This tree beside `--baseline`, each measured `--rounds` times alternately; medians."""
    runs: dict[str, list[dict]] = {"baseline": [], "now": []}
    with tempfile.TemporaryDirectory() as tmp:
        old = checkout(args.baseline, Path(tmp))
        known = subprocess.run([sys.executable, "-c", "from etilc_ros.laws import LAW_NAMES; print(*LAW_NAMES)"],
                               env={**os.environ, "PYTHONPATH": str(old)}, cwd=old, capture_output=True, text=True,
                               check=True, timeout=120).stdout.split()
        laws = [law for law in laws if law in known]  # the laws both trees have
        common = ["--repeat", str(args.repeat), *[f"--law={law}" for law in laws]]
        common += [f"--config={p}" for p in args.config or []] + ([] if args.laws_only else ["--with-joints"])
        for _ in range(args.rounds):
            runs["baseline"].append(measure_in(old, common))
            runs["now"].append(measure_in(HERE, common))

    def med(which: str, group: str, name: str, key: str) -> float:
        return statistics.median(r[group][name][key] for r in runs[which])

    print(f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; baseline {args.baseline} beside this tree, "
          f"{args.rounds} alternate rounds of {args.repeat} trials, medians, us per 1 ms tick ({args.clock} clock)")
    print(f"{'law':<10} {'loop old':>9} {'loop now':>9} {'now/old':>8} {'plant old':>10} {'plant now':>10} "
          f"{'law old':>8} {'law now':>8} {'now/old':>8}")
    for law in laws:
        lo, ln = med("baseline", "laws", law, "loop_us"), med("now", "laws", law, "loop_us")
        po, pn = med("baseline", "laws", law, "plant_us"), med("now", "laws", law, "plant_us")
        wo, wn = med("baseline", "laws", law, "law_us"), med("now", "laws", law, "law_us")
        print(f"{law:<10} {lo:>9.1f} {ln:>9.1f} {ln / lo:>8.2f} {po:>10.1f} {pn:>10.1f} {wo:>8.1f} {wn:>8.1f} {wn / wo:>8.2f}")
    if not args.laws_only:
        print("\netilc, 2 and 7 joints")
        print(f"{'arm':<22} {'which':<9} {'loop us':>9} {'plant us':>9} {'law us':>8}")
        for which in ("baseline", "now"):
            for name, _ in ARMS:
                print(f"{name:<22} {which:<9} {med(which, 'arms', name, 'loop_us'):>9.1f} "
                      f"{med(which, 'arms', name, 'plant_us'):>9.1f} {med(which, 'arms', name, 'law_us'):>8.1f}")
        two, seven = ARMS[0][0], ARMS[1][0]
        for which in ("baseline", "now"):
            ratios = [med(which, "arms", seven, key) / med(which, "arms", two, key) for key in ("loop_us", "plant_us", "law_us")]
            print(f"{'ratio 7 / 2, ' + which:<32} loop {ratios[0]:.2f}  plant {ratios[1]:.2f}  law {ratios[2]:.2f}"
                  f"   (target: law ratio <= 5)")
    if args.json:
        Path(args.json).write_text(json.dumps({"baseline": args.baseline, "runs": runs}, indent=2) + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", action="append", metavar="YAML", help="parameter files (default: config/paper.yaml)")
    parser.add_argument("--law", action="append", choices=LAW_NAMES, help="laws to time (default: all four)")
    parser.add_argument("--repeat", type=int, default=5, help="trials per measurement; the median is reported")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument("--joints-only", action="store_true", help="only the 2- and 7-joint comparison")
    parser.add_argument("--baseline", metavar="REV", help="also time git revision REV, beside this tree")
    parser.add_argument("--rounds", type=int, default=3, help="with --baseline: alternate rounds (default 3)")
    parser.add_argument("--laws-only", action="store_true", help="with --baseline: without the 2-/7-joint table")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="what is timed: the wall clock (default) or the process's CPU time (shared machines)")
    parser.add_argument("--measure", metavar="PATH", help=argparse.SUPPRESS)
    parser.add_argument("--with-joints", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    global CLOCK
    if args.clock == "cpu":
        os.environ["ETILC_BENCH_CLOCK"] = "cpu"
        CLOCK = time.process_time
    if args.measure:
        figures = measure(args.config or [str(REPO / "config" / "paper.yaml")], args.law or list(LAW_NAMES), args.repeat,
                          args.with_joints)
        Path(args.measure).write_text(json.dumps(figures) + "\n")
        return 0
    if args.baseline:
        return compare(args, args.config or [str(REPO / "config" / "paper.yaml")], args.law or list(LAW_NAMES))
    if args.joints_only:
        joints = bench_joints(args.repeat)
        if args.json:
            Path(args.json).write_text(json.dumps({"joints": joints}, indent=2) + "\n")
        return 0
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
    joints = bench_joints(args.repeat)
    if args.json:
        Path(args.json).write_text(json.dumps({"target_us": TARGET_US, "laws": figures, "joints": joints}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
