"""Per-iteration figures computed from what the controller sees: J_k and max |tau|, and what
the convergence proof tracks.

J_k = max over t in [t_eps, T] of sum_i |q~_i(t)| (section VI, after fig. 15).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from etilc_ros.laws.base import LearningLaw
from etilc_ros.laws.reference import CosineReference
from etilc_sim.model import Vector


@dataclass
class IterationMetrics:
    """Accumulates J_k and max |tau| sample by sample; `reset()` at each iteration start."""

    reference: CosineReference
    t_eps_s: float
    j_k: float = 0.0
    max_abs_tau: float = 0.0
    samples: int = 0

    def reset(self) -> None:
        self.j_k = 0.0
        self.max_abs_tau = 0.0
        self.samples = 0

    def observe(self, t: float, q: Vector, tau: Vector) -> None:
        """Record one sample: its tracking error (counted from t_eps on) and its torque."""
        self.samples += 1
        # on floats: a handful of joints costs less than the numpy calls around them
        if t >= self.t_eps_s - 1e-12:
            err = sum(map(abs, (np.asarray(q, dtype=float) - self.reference.position(t)).tolist()))
            if err > self.j_k or err != err:  # a NaN is kept: no later sample hides it
                self.j_k = err
        for value in np.asarray(tau, dtype=float).tolist():
            peak = abs(value)
            if peak > self.max_abs_tau or peak != peak:
                self.max_abs_tau = peak

    @property
    def finite(self) -> bool:
        return math.isfinite(self.j_k) and math.isfinite(self.max_abs_tau)


def percentile_or_nan(values: object, q: float) -> float:
    """The q-th percentile of `values`, NaN when there are none."""
    data = np.asarray(values, dtype=float)
    return float(np.percentile(data, q)) if data.size else float("nan")


@dataclass(frozen=True)
class ProofFigures:
    """What the proof of Theorem 1 tracks, for one iteration k:

    - `s_sq_integral`: the integral of s_k^T s_k over [0, T] (rad^2/s), the quantity that (41)
      sends to zero; summed over the held samples, `sum_{j<N} s(t_j)^T s(t_j) dt`;
    - `theta_norm`, `eta_norm`: `max_t |theta_k(t)|` and `max_t |eta_k(t)|` (Euclidean norm on
      the sample grid), which the proof shows bounded (section V, part C).

    None where the law has no such signal (ptype, pdtype, qfiltered have no s, theta, eta;
    rectified has s_r and its lumped theta, no eta).
    """

    s_sq_integral: float | None = None
    theta_norm: float | None = None
    eta_norm: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        return {"s_sq_integral": self.s_sq_integral, "theta_norm": self.theta_norm, "eta_norm": self.eta_norm}


def sup_norm(signal: np.ndarray) -> float:
    """`max_j |x(t_j)|` of a signal on the grid, shape (n_samples, dim)."""
    return float(np.max(np.sqrt(np.sum(signal * signal, axis=1))))


def proof_figures(law: LearningLaw) -> ProofFigures:
    """The figures of the iteration the law last completed (call after `end_iteration`)."""
    signals = law.memory.signals
    theta, eta = signals.get("theta"), signals.get("eta")
    return ProofFigures(
        s_sq_integral=law.s_sq_integral,
        theta_norm=None if theta is None else sup_norm(theta),
        eta_norm=None if eta is None else sup_norm(eta),
    )


@dataclass
class LoopStatistics:
    """What the simulator (or a driver) measures of one trial's 1 kHz loop.

    `late`: integration steps that had no command answering the state before them (the held
    command was used instead); `latency`: wall time from publishing a state to receiving the
    command that answers it.
    """

    ticks: int = 0
    late: int = 0
    stale: int = 0
    watchdog: int = 0
    latencies_s: list[float] = field(default_factory=list)

    def reset(self) -> None:
        self.ticks = self.late = self.stale = self.watchdog = 0
        self.latencies_s = []

    def as_dict(self) -> dict[str, float | int]:
        lat = np.asarray(self.latencies_s, dtype=float)
        p50, p99, peak = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99)), float(lat.max())) if lat.size else (
            float("nan"), float("nan"), float("nan"))
        return {
            "ticks": self.ticks,
            "late": self.late,
            "stale": self.stale,
            "watchdog": self.watchdog,
            "latency_p50_s": p50,
            "latency_p99_s": p99,
            "latency_max_s": peak,
        }
