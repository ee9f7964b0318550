"""How long the `etilc` command line takes to answer: start-up, not work.

Times, as separate processes, each `--repeat` times (median and best, wall clock):

  python      `python -c pass`: the interpreter alone, the floor every command pays
  help        `etilc --help`
  usage       `etilc offline --config config/paper.yaml --iterations 0` (a usage error, exit 64)
  offline     `etilc offline --config config/paper.yaml --iterations 1`, and of it the start-up:
              the whole run less the iteration (the `wall (s)` its row prints)

and, for `etilc --help`, the modules a fresh interpreter holds afterwards (numpy, scipy, rclpy?).

`--baseline REV` times the same commands for the code of git revision REV (its tree exported
into a temporary directory, put first on PYTHONPATH), interleaved with this tree's runs, and
prints both with the ratio: machines and their load differ, so only a baseline measured in the
same run is a yardstick.

Run: `.venv/bin/python bench/cli_startup.py [--repeat 5] [--baseline 7f42dc1]`.
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAPER = str(REPO / "config" / "paper.yaml")
COMMANDS: dict[str, list[str]] = {
    "python": ["-c", "pass"],
    "help": ["-m", "etilc_ros.cli", "--help"],
    "usage": ["-m", "etilc_ros.cli", "offline", "--config", PAPER, "--iterations", "0"],
    "offline": ["-m", "etilc_ros.cli", "offline", "--config", PAPER, "--iterations", "1"],
}
EXPECTED_STATUS = {"python": 0, "help": 0, "usage": 64, "offline": 0}
HEAVY = ("numpy", "scipy", "scipy.signal", "yaml", "rclpy", "rosbags", "matplotlib", "pinocchio")


def export_tree(rev: str, into: Path) -> Path:
    """The files of git revision `rev` under `into` (no checkout of this worktree is touched)."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", rev], check=True,
                             capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    return into


def run_once(name: str, tree: Path) -> tuple[float, float | None]:
    """Wall time of one command for the code in `tree`; for `offline` also its iteration's wall."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    result = subprocess.run([sys.executable, *COMMANDS[name]], cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if result.returncode != EXPECTED_STATUS[name]:
        raise SystemExit(f"{name} in {tree}: exit {result.returncode}, expected {EXPECTED_STATUS[name]}\n"
                         f"{result.stdout}{result.stderr}")
    iteration = None
    if name == "offline":  # the row of k = 0: "   0  <J>  <max|tau|>  <s^T s>  <wall>"
        row = next(line for line in result.stdout.splitlines() if line.split()[:1] == ["0"])
        iteration = float(row.split()[-1])
    return wall, iteration


def loaded_modules(tree: Path) -> list[str]:
    """Which of HEAVY a fresh interpreter holds after `etilc --help` (for the code in `tree`)."""
    probe = ("import sys\nfrom etilc_ros.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
             f"print('loaded:', *(m for m in {HEAVY!r} if m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", probe], cwd=tree, env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1].split()[1:]


def measure(trees: dict[str, Path], repeat: int) -> dict[str, dict[str, list[float]]]:
    samples: dict[str, dict[str, list[float]]] = {label: {} for label in trees}
    for _ in range(repeat):
        for name in COMMANDS:
            for label, tree in trees.items():  # interleaved: both trees see the same load
                wall, iteration = run_once(name, tree)
                samples[label].setdefault(name, []).append(wall)
                if iteration is not None:
                    samples[label].setdefault("offline start-up", []).append(wall - iteration)
    return samples


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per command (default 5)")
    parser.add_argument("--baseline", metavar="REV", help="also time git revision REV, interleaved")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="etilc-cli-bench-") as tmp:
        trees = {"this tree": REPO}
        if args.baseline:
            trees = {f"baseline {args.baseline}": export_tree(args.baseline, Path(tmp)), **trees}
        samples = measure(trees, args.repeat)
        labels = list(trees)
        print(f"wall clock (s), median (best) of {args.repeat} runs; {sys.executable}")
        header = f"{'command':<18}" + "".join(f"{label:>24}" for label in labels)
        print(header + (f"{'ratio':>8}" if len(labels) == 2 else ""))
        for name in samples[labels[-1]]:
            cells = [f"{statistics.median(samples[lb][name]):>15.3f} ({min(samples[lb][name]):.3f})" for lb in labels]
            line = f"{name:<18}" + "".join(f"{c:>24}" for c in cells)
            if len(labels) == 2:
                line += f"{statistics.median(samples[labels[1]][name]) / statistics.median(samples[labels[0]][name]):>8.2f}"
            print(line)
        for label, tree in trees.items():
            print(f"after `etilc --help`, {label} holds: {', '.join(loaded_modules(tree)) or 'none of ' + ', '.join(HEAVY)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
