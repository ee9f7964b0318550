"""Remark 5, eqs. (57)-(60): the scheme made robust to a bounded disturbance d_k.

    tau_k = -gamma1 s + Phi theta_k + W eta_k - d^_k sat_1(s / nu)      (57)
    (14) and (15) as in `etilc`                                         (58)-(59)
    d^_k = sat_dbar(d^_{k-1}) + gamma4 |s|,  d^_{-1} = 0                 (60)

The boundary layer adds the slope `d^/nu` to the same-sample feedback; the sampled error
accounts for it with the last iteration's estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.base import TrialGrid, saturate
from etilc_ros.laws.etilc import EtilcGains, EtilcLaw
from etilc_ros.laws.reference import CosineReference
from etilc_ros.params import table_default
from etilc_sim.model import RegressorModel, Vector


@dataclass(frozen=True)
class RobustGains:
    """gamma4, nu and d_bar are not given by the paper; see config/paper.yaml."""

    gamma4: float = table_default("robust.gamma4")
    nu: float = table_default("robust.nu")
    d_bar: float = table_default("robust.d_bar")


class RobustLaw(EtilcLaw):
    """Memory `theta`, `eta` and `d_hat` (one bound per joint)."""

    name = "robust"

    def __init__(
        self,
        *,
        model: RegressorModel,
        reference: CosineReference,
        grid: TrialGrid,
        gains: EtilcGains,
        robust: RobustGains,
    ) -> None:
        self.robust = robust
        super().__init__(model=model, reference=reference, grid=grid, gains=gains)

    def signal_sizes(self) -> dict[str, int]:
        return {**super().signal_sizes(), "d_hat": self.n_joints}

    def _prepare(self) -> None:
        super()._prepare()
        # sat(d^_{k-1}(t)) of (60) on the whole grid, once per iteration
        self._d_previous = saturate(self.memory.signals["d_hat"], self.robust.d_bar)

    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        g, r = self.gains, self.robust
        terms = self._tracking_terms_at(j, q, dq)
        w = terms.w
        d_memory = self._d_previous[j]
        gain = self._gamma1_identity + g.gamma3 * (w @ w.T)
        gain.flat[:: self.n_joints + 1] += d_memory / r.nu  # + diag(d^_{k-1} / nu)
        s_bar = g.sampling.sampled_error(terms.s, gain, dt)
        self._accumulate_s(j, terms.s, dt)
        eta = self._eta_previous[j] - g.gamma3 * (w.T @ s_bar)
        d_hat = d_memory + r.gamma4 * np.abs(s_bar)
        tau = -g.gamma1 * s_bar + terms.phi @ self._theta + w @ eta - d_hat * saturate(s_bar / r.nu, 1.0)
        self._current["eta"][j] = eta
        self._current["theta"][j] = self._theta
        self._current["d_hat"][j] = d_hat
        self._advance_theta(j, terms.phi, s_bar, dt)
        return tau
