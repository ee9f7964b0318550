"""Per-iteration figures computed from what the controller sees: J_k and max |tau|.

J_k = max over t in [t_eps, T] of sum_i |q~_i(t)| (section VI, after fig. 15).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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
        if t >= self.t_eps_s - 1e-12:
            qd, _, _ = self.reference.evaluate(t)
            err = float(np.sum(np.abs(q - qd)))
            if not err <= self.j_k:  # also catches NaN
                self.j_k = err
        peak = float(np.max(np.abs(tau)))
        if not peak <= self.max_abs_tau:
            self.max_abs_tau = peak

    @property
    def finite(self) -> bool:
        return math.isfinite(self.j_k) and math.isfinite(self.max_abs_tau)
