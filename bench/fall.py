"""Iteration 0 on the Panda of config/panda.yaml at 250 Hz when it starts from a fall: the arm
(no gravity compensation) hangs at zero effort for `--fall` samples before sample 0, as an
uncompensated driver's arm did between its home and the first command before `arm.idle: hold`.
From theta = 0 and from the URDF's theta (`theta0`), with the URDF's effort limits and no
`abort.max_tau_nm`: J_0, the law's peak |tau| and the sample it happens at.

Run: `.venv/bin/python bench/fall.py [--fall 0 25 40 50]`
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment

CONFIG = Path(__file__).resolve().parents[1] / "config" / "panda.yaml"
HOME_OFFSET_RAD = 0.03  # the start: q_d(0) + 0.03 rad on every joint, at rest


def iteration_zero(theta0: str, fall: int) -> tuple[float, float, int]:
    """J_0, the peak of the law's |tau| and its sample, after `fall` samples of zero effort."""
    config = load_config([CONFIG], {"/**": {"trial.dt_s": 0.004, "abort.max_tau_nm": 1.0e15},
                                    "etilc_controller": {"theta0": theta0}})
    experiment = OfflineExperiment(config)
    core, sim = experiment.core, experiment.sim
    reference = config.shared.reference
    home = np.array(reference.offset_rad) + np.array(reference.amplitude_rad)  # q_d(0)
    sim.reset(home + HOME_OFFSET_RAD, np.zeros(home.size), config.sim.disturbance.phases(0, 0))
    for _ in range(fall):
        sim.step(np.zeros(home.size))
    core.prepare()
    core.start(0, sim.q.copy(), sim.dq.copy())
    n = config.shared.grid.n_ticks
    peaks = np.empty(n + 1)
    for j in range(n + 1):
        command = core.sample(j, sim.q.copy(), sim.dq.copy())
        core.record()
        peaks[j] = max(map(abs, core.tau))
        if j < n:
            sim.step(np.array(command))
    out = core.end_iteration()
    return out.j, float(peaks.max()), int(peaks.argmax())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fall", type=int, nargs="+", default=[0, 25, 40, 50], help="samples of zero effort")
    args = parser.parse_args()
    print(f"{'fall':>5} {'theta0':>6} {'J_0 (rad)':>10} {'peak |tau| (N m)':>17} {'at sample':>9}")
    for fall in args.fall:
        for theta0 in ("zero", "model"):
            j, peak, at = iteration_zero(theta0, fall)
            print(f"{fall:>5} {theta0:>6} {j:>10.4f} {peak:>17.1f} {at:>9}")


if __name__ == "__main__":
    main()
