"""B trials of one law on one arm, advanced together: plant, law and metrics on arrays over B.

The loop of `etilc_ros.experiment.OfflineExperiment`, per sample j: the law's torque, the
metrics (J_k from t_eps on, max |tau|), then one held step of the plant. A trial that
diverges (torque or state non-finite or past `DIVERGENCE_LIMIT`) is marked at that iteration;
its column is left to run on (it touches no other trial).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from etilc_ros.batch.errors import BatchError
from etilc_ros.batch.laws import BatchLaw, make_batch_law
from etilc_ros.config import ExperimentConfig, rectified_geometry
from etilc_ros.experiment import DIVERGENCE_LIMIT
from etilc_sim.simulation import ArmSimulation
from etilc_sim.model import RegressorModel, RobotModel

#: the laws with a vectorized form (all of them)
BATCH_LAWS = ("etilc", "robust", "iteration_domain", "time_domain", "ptype", "pdtype", "qfiltered", "rectified")
PROGRESS_TICKS = 500  # samples between two progress calls


@dataclass
class BatchIterationResult:
    """Iteration k of every trial: arrays over B (None where the law has no such signal)."""

    k: int
    j: np.ndarray
    max_abs_tau: np.ndarray
    diverged: np.ndarray
    s_sq_integral: np.ndarray | None
    theta_norm: np.ndarray | None
    eta_norm: np.ndarray | None


def check_batchable(config: ExperimentConfig) -> None:
    """Raise BatchError unless the config's arm has a batch form: its plant `held_step` and its
    regressor `stacked_regressor` take a leading batch axis (the RobotModel and RegressorModel
    protocols of etilc_sim.model; the two-link arm of (48) and any serial chain do)."""
    arm, geometry = config.sim.arm, config.shared.geometry
    if not isinstance(arm, RobotModel) or not isinstance(geometry, RegressorModel):
        raise BatchError(f"the vectorized trials need an arm model with a batch form (etilc_sim.model.RobotModel), "
                         f"not {type(arm).__name__}")


def batch_signature(config: ExperimentConfig, law: str) -> tuple[object, ...]:
    """What trials must share to run in one pass: the arm, grid, reference, simulation (every
    parameter of the shared and simulator sections, as resolved), the law and its non-numeric
    options. Numeric gains and seeds may differ."""
    controller = config.raw.get("etilc_controller", {})
    options = tuple(sorted((k, v) for k, v in controller.items() if isinstance(v, str) and k != "checkpoint_dir"))
    sections = tuple(repr(sorted(config.raw.get(name, {}).items())) for name in ("/**", "etilc_sim"))
    return (sections, config.shared.grid, config.sim.integrator, config.sim.initial_state, config.sim.disturbance,
            law, options)


class BatchExperiment:
    """Iterations of `law` for trials `(configs[i], seeds[i])`, all in one vectorized pass."""

    def __init__(self, configs: Sequence[ExperimentConfig], seeds: Sequence[int], law: str | None = None) -> None:
        if not configs or len(configs) != len(seeds):
            raise BatchError(f"need one seed per config, got {len(configs)} configs and {len(seeds)} seeds")
        name = law or configs[0].controller.law
        check_batchable(configs[0])
        signature = batch_signature(configs[0], name)
        for i, config in enumerate(configs):
            if batch_signature(config, law or config.controller.law) != signature:
                raise BatchError(f"trial {i} differs from trial 0 in more than numeric gains and seed")
        if name not in BATCH_LAWS:
            raise BatchError(f"law {name!r} has no vectorized form")
        first = configs[0]
        self.configs = list(configs)
        self.seeds = [int(s) for s in seeds]
        self.law_name = name
        self.n_trials = len(configs)
        grid = first.shared.grid
        self.n_ticks = grid.n_ticks
        self.plant = ArmSimulation(first.sim.arm, first.sim.integrator, first.sim.disturbance)  # over a batch of states
        g = rectified_geometry(first.controller, first.shared).gravity_mps2 if name == "rectified" else 0.0  # (55)
        self.law: BatchLaw = make_batch_law(name, self.configs, g)
        times = grid.times()
        self.j_eps = int(np.argmax(times >= first.shared.t_eps_s - 1e-12))  # J_k counts from t_eps (metrics.py)
        self.iteration = 0
        self.diverged = np.zeros(self.n_trials, dtype=bool)

    def run_iteration(self, on_progress: Callable[[int, int], None] | None = None) -> BatchIterationResult:
        """One iteration of every trial; `on_progress(samples done, samples in all)` now and then."""
        k = self.iteration
        initial = [c.sim.initial_state.draw(seed, k) for c, seed in zip(self.configs, self.seeds)]
        q0 = np.stack([q for q, _ in initial])
        dq0 = np.stack([dq for _, dq in initial])
        phases = np.stack([c.sim.disturbance.phases(seed, k) for c, seed in zip(self.configs, self.seeds)])
        plant, law = self.plant, self.law
        plant.reset(q0, dq0, phases)
        law.start_iteration(plant.q.T.copy(), plant.dq.T.copy())
        n = self.n_ticks
        torque, step, cos, sin = law.torque, plant.step, np.cos, np.sin
        with np.errstate(all="ignore"):
            for j in range(n):
                x = plant.x.T  # (2 n, B), what the laws read
                step(np.stack(torque(j, x, cos(x[1]), sin(x[1])), axis=-1))
                if on_progress is not None and j % PROGRESS_TICKS == 0:
                    on_progress(j, n + 1)
            x = plant.x.T
            torque(n, x, cos(x[1]), sin(x[1]))  # the command at t = T: computed and learned, never held
            law.end_iteration()
            j_k, peak = law.figures(self.j_eps)
            state = np.abs(plant.x.T)
            failed = (~np.isfinite(peak) | (peak > DIVERGENCE_LIMIT) | ~np.isfinite(j_k)
                      | ~np.all(np.isfinite(state), axis=0) | np.any(state > DIVERGENCE_LIMIT, axis=0))
            theta_norm, eta_norm = law.norms()
        self.diverged |= failed
        self.iteration += 1
        if on_progress is not None:
            on_progress(n + 1, n + 1)
        return BatchIterationResult(k, j_k, peak, self.diverged.copy(), law.s_sq_integral if law.tracks_s else None,
                                    theta_norm, eta_norm)
