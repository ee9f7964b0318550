"""Comparison A, eq. (50): learning on the last trial's torque, `tau_k = tau_{k-1} + Gamma (q_d - q_k)`.

The paper calls it D-type; the correction uses the position error, so it is P-type.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.base import LearningLaw, TrialGrid
from etilc_ros.laws.reference import Reference
from etilc_ros.params import table_default
from etilc_sim.model import Vector


@dataclass(frozen=True)
class PTypeGains:
    """Gamma = diag(learning_gain); the paper: 0.9 I."""

    learning_gain: tuple[float, ...] = table_default("ptype.learning_gain")


class PTypeLaw(LearningLaw):
    """Memory `tau`: the torque of the last trial on the sample grid."""

    name = "ptype"

    def __init__(self, *, n_joints: int, reference: Reference, grid: TrialGrid, gains: PTypeGains) -> None:
        self.gains = gains
        self._gamma = np.asarray(gains.learning_gain, dtype=float)
        super().__init__(reference=reference, grid=grid, n_joints=n_joints)

    def signal_sizes(self) -> dict[str, int]:
        return {"tau": self.n_joints}

    def _begin(self, q0: Vector, dq0: Vector) -> None:
        pass

    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        tau = self.memory.signals["tau"][j] + self._gamma * (self._reference_on_grid[0][j] - q)
        self._current["tau"][j] = tau
        return tau
