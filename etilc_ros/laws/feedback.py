"""PD feedback and PD learning gains of the classical ILC baselines (`pdtype`, `qfiltered`).

Both laws command a learned feedforward plus a PD feedback on the current error,

    tau_k(t) = u_k(t) + Kp e_k(t) + Kd de_k(t),   e = q_d - q,  de = dq_d - dq,

with diagonal gains (one entry per joint), as in the parallel architecture of Bristow,
Tharayil, Alleyne (IEEE Control Systems Magazine 26(3), 2006, fig. 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.errors import LawError
from etilc_sim.model import Vector


def _checked(name: str, values: tuple[float, ...], n_joints: int) -> Vector:
    v = np.asarray(values, dtype=float)
    if v.shape != (n_joints,):
        raise LawError(f"{name} must have {n_joints} elements (one per joint), got {len(values)}")
    if not (np.all(np.isfinite(v)) and np.all(v >= 0.0)):
        raise LawError(f"{name} must be finite and >= 0, got {list(values)}")
    return v


@dataclass(frozen=True)
class PDGains:
    """Diagonal proportional (N m/rad) and derivative (N m s/rad) gains."""

    kp: tuple[float, ...]
    kd: tuple[float, ...]

    def arrays(self, n_joints: int, what: str) -> tuple[Vector, Vector]:
        """`(kp, kd)` as arrays, checked for length and sign (`what` names them in errors)."""
        return _checked(f"{what}.kp", self.kp, n_joints), _checked(f"{what}.kd", self.kd, n_joints)
