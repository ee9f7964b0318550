"""Baseline: Q-filtered ILC on the previous iteration's error, with PD feedback.

    tau_k(t)   = u_k(t) + Kp e_k(t) + Kd de_k(t)                     (PD feedback)
    u_{k+1}    = Q [u_k + Lp e_k + Ld de_k],  u_0 = 0                (learning, filtered)

the standard design of Bristow, Tharayil, Alleyne (IEEE Control Systems Magazine 26(3),
2006, eq. (6) and section "Q-filter"): Q is a zero-phase low-pass filter, a Butterworth
filter of order `order` and cut-off `cutoff_hz` run forward and backward over the whole
trial (`scipy.signal.sosfiltfilt`, squared magnitude, no phase). Q trades the asymptotic
error for robustness: it stops learning above the cut-off, where the model is uncertain and
the non-repeating part of the error lives.

The update is applied when the iteration ends (it needs the whole trial). A sample the loop
missed keeps the feedforward it had, as in every other law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.base import TrialGrid
from etilc_ros.laws.errors import LawError
from etilc_ros.laws.pdtype import PDTypeGains, PDTypeLaw
from etilc_ros.laws.reference import Reference
from etilc_ros.params import table_default
from etilc_sim.model import Vector


@dataclass(frozen=True)
class QFilteredGains(PDTypeGains):
    """PD feedback, PD learning gains (as `pdtype`) and the Q filter (Butterworth order, cut-off in Hz)."""

    cutoff_hz: float = table_default("qfiltered.cutoff_hz")
    order: int = table_default("qfiltered.order")


def q_filter_sections(cutoff_hz: float, order: int, dt_s: float) -> np.ndarray:
    """Second-order sections of the Butterworth low-pass used forward and backward as Q."""
    nyquist = 0.5 / dt_s
    if not 0.0 < cutoff_hz < nyquist:
        raise LawError(f"qfiltered.cutoff_hz must be in (0, {nyquist:g}) Hz (the Nyquist rate), got {cutoff_hz:g}")
    if not 1 <= order <= 8:
        raise LawError(f"qfiltered.order must be in [1, 8], got {order}")
    from scipy.signal import butter  # here, not at import: scipy.signal takes about 1 s to load

    return butter(order, cutoff_hz, btype="low", fs=1.0 / dt_s, output="sos")


def apply_q_filter(sections: np.ndarray, signal: np.ndarray) -> np.ndarray:
    """Q applied along the time axis (axis 0) of `signal`, zero phase."""
    from scipy.signal import sosfiltfilt

    return sosfiltfilt(sections, signal, axis=0)


class QFilteredLaw(PDTypeLaw):
    """`pdtype`'s feedback and update, with Q applied to the update when the iteration ends.
    Memory `u_ff`: the feedforward of the next iteration on the sample grid."""

    name = "qfiltered"

    def __init__(self, *, n_joints: int, reference: Reference, grid: TrialGrid, gains: QFilteredGains) -> None:
        self._sections = q_filter_sections(gains.cutoff_hz, gains.order, grid.dt_s)
        super().__init__(n_joints=n_joints, reference=reference, grid=grid, gains=gains)
        self._reached = np.zeros(grid.n_samples, dtype=bool)

    def _begin(self, q0: Vector, dq0: Vector) -> None:
        super()._begin(q0, dq0)
        self._reached = np.zeros(self.grid.n_samples, dtype=bool)

    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        self._reached[j] = True  # u_k + L e_k of this sample, filtered at the end
        return super()._step(j, t, dt, q, dq, skipped)

    def end_iteration(self) -> None:
        """Apply Q to `u_k + L e_k` over the trial, then commit it as u_{k+1}."""
        if self.active:
            unfiltered = self._current["u_ff"]
            filtered = apply_q_filter(self._sections, unfiltered)
            self._current["u_ff"] = np.where(self._reached[:, None], filtered, unfiltered)
        super().end_iteration()
