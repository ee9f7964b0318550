"""Baseline: Arimoto-style PD-type ILC on the previous iteration's error, with PD feedback.

    tau_k(t)   = u_k(t) + Kp e_k(t) + Kd de_k(t)                (PD feedback)
    u_{k+1}(t) = u_k(t) + Lp e_k(t) + Ld de_k(t),  u_0 = 0      (PD-type learning)

with `e = q_d - q`, `de = dq_d - dq` (Arimoto, Kawamura, Miyazaki, J. Robotic Systems 1(2),
1984: the D-type update on the velocity error, here with a P term; Bristow, Tharayil,
Alleyne, IEEE CSM 2006, eq. (6) with L = Lp + Ld d/dt and Q = 1). The memory `u_ff` holds the
feedforward the next iteration applies. Nothing removes the initial error: every
iteration's `e_k(0)` is learned as if it would repeat.
"""

from __future__ import annotations

from dataclasses import dataclass

from etilc_ros.laws.base import LearningLaw, TrialGrid
from etilc_ros.laws.feedback import PDGains
from etilc_ros.laws.reference import Reference
from etilc_sim.model import Vector


@dataclass(frozen=True)
class PDTypeGains:
    """PD feedback `feedback` and the learning gains Lp (N m/rad), Ld (N m s/rad)."""

    feedback: PDGains
    learning: PDGains


class PDTypeLaw(LearningLaw):
    """Memory `u_ff`: the feedforward of the next iteration on the sample grid."""

    name = "pdtype"

    def __init__(self, *, n_joints: int, reference: Reference, grid: TrialGrid, gains: PDTypeGains) -> None:
        self.gains = gains
        self._kp, self._kd = gains.feedback.arrays(n_joints, "feedback")
        self._lp, self._ld = gains.learning.arrays(n_joints, f"{self.name}.learning")
        super().__init__(reference=reference, grid=grid, n_joints=n_joints)

    def signal_sizes(self) -> dict[str, int]:
        return {"u_ff": self.n_joints}

    def _prepare(self) -> None:
        self._feedforward = self.memory.signals["u_ff"]  # u_k on the grid

    def _begin(self, q0: Vector, dq0: Vector) -> None:
        pass  # nothing of u_k depends on the initial state

    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        qd, dqd, _ = self._reference_on_grid
        e = qd[j] - q
        de = dqd[j] - dq
        u = self._feedforward[j]
        self._current["u_ff"][j] = u + self._lp * e + self._ld * de
        return u + self._kp * e + self._kd * de
