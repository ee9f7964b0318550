"""The offline experiment: simulated arm + learning law, one iteration at a time.

The ROS loop calls the same functions in the same order (reset from `(seed, k)`, then per
sample `law.update` -> `metrics.observe` -> `sim.step`), so a lockstep ROS run can be
compared with this one number for number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from etilc_ros.config import ExperimentConfig, make_law
from etilc_ros.laws import LearningLaw
from etilc_ros.metrics import IterationMetrics, ProofFigures, proof_figures
from etilc_sim.model import Vector
from etilc_sim.simulation import ArmSimulation

DIVERGENCE_LIMIT = 1.0e6  # |q|, |dq| or |tau| past this is a diverged run


class DivergenceError(RuntimeError):
    """The closed loop left every sensible bound (non-finite or huge state or torque)."""

    def __init__(self, k: int, t: float, what: str) -> None:
        super().__init__(f"iteration {k} diverged at t = {t:.3f} s: {what}")
        self.k = k
        self.t = t


@dataclass
class Trace:
    """Samples of one iteration, for plots: times (N+1), q, dq, tau (N+1, n)."""

    times: Vector
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray


@dataclass
class IterationResult:
    k: int
    j: float
    max_abs_tau: float
    q0: Vector
    dq0: Vector
    trace: Trace | None = field(default=None, repr=False)
    proof: ProofFigures = field(default_factory=ProofFigures)

    def as_dict(self) -> dict[str, object]:
        return {"k": self.k, "valid": True, "J": self.j, "max_abs_tau": self.max_abs_tau,
                "q0": [float(v) for v in self.q0], "dq0": [float(v) for v in self.dq0], **self.proof.as_dict()}


def check_finite(k: int, t: float, x: Vector, tau: Vector) -> None:
    """Raise `DivergenceError` when the state or torque is non-finite or beyond any sense."""
    for name, v in (("state", x), ("torque", tau)):
        values = np.asarray(v, dtype=float).tolist()
        total = sum(values)
        # fast path on floats: no NaN (it would make the sum NaN, and NaN != NaN), all within the limit
        if total == total and max(values) <= DIVERGENCE_LIMIT and min(values) >= -DIVERGENCE_LIMIT:
            continue
        peak = float(np.max(np.abs(v)))
        if not math.isfinite(peak):
            raise DivergenceError(k, t, f"{name} is not finite")
        if peak > DIVERGENCE_LIMIT:
            raise DivergenceError(k, t, f"|{name}| reached {peak:.3g}")


class OfflineExperiment:
    """Runs iterations of one law against the simulated arm of the config."""

    def __init__(self, config: ExperimentConfig, *, law: str | None = None, seed: int | None = None) -> None:
        self.config = config
        self.seed = config.trial.seed if seed is None else seed
        self.law: LearningLaw = make_law(config.controller, config.shared, law)
        self.sim = ArmSimulation(config.sim.arm, config.sim.integrator, config.sim.disturbance)
        self.metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)

    def run_iteration(self, *, keep_trace: bool = False) -> IterationResult:
        cfg = self.config
        k = self.law.iteration
        grid = cfg.shared.grid
        dt = grid.dt_s
        q0, dq0 = cfg.sim.initial_state.draw(self.seed, k)
        self.sim.reset(q0, dq0, cfg.sim.disturbance.phases(self.seed, k))
        self.law.start_iteration(self.sim.q.copy(), self.sim.dq.copy())
        self.metrics.reset()
        n = grid.n_ticks
        trace = None
        if keep_trace:
            joints = self.sim.model.n_joints
            trace = Trace(grid.times(), np.empty((n + 1, joints)), np.empty((n + 1, joints)), np.empty((n + 1, joints)))
        for j in range(n + 1):
            t = j * dt
            q, dq = self.sim.q.copy(), self.sim.dq.copy()
            tau = self.law.update(t, dt, q, dq)
            check_finite(k, t, self.sim.x, tau)
            self.metrics.observe(t, q, tau)
            if trace is not None:
                trace.q[j], trace.dq[j], trace.tau[j] = q, dq, tau
            if j < n:
                self.sim.step(tau)
        self.law.end_iteration()
        return IterationResult(k, self.metrics.j_k, self.metrics.max_abs_tau, q0, dq0, trace, proof_figures(self.law))

    def run(
        self, iterations: int, on_iteration: Callable[[IterationResult], None] | None = None
    ) -> list[IterationResult]:
        results = []
        for _ in range(iterations):
            result = self.run_iteration()
            results.append(result)
            if on_iteration is not None:
                on_iteration(result)
        return results
