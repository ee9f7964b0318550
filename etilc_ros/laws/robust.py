"""Remark 5, eqs. (57)-(60): the scheme made robust to a bounded disturbance d_k.

    tau_k = -gamma1 s + Phi theta_k + W eta_k - d^_k sat_1(s / nu)      (57)
    (14) and (15) as in `etilc`                                         (58)-(59)
    d^_k = sat_dbar(d^_{k-1}) + gamma4 |s|,  d^_{-1} = 0                 (60)

The boundary layer adds the slope `d^/nu` to the same-sample feedback; the sampled error
accounts for it with the last iteration's estimate. The per-sample law is
`etilc_ros.laws.etilc.EtilcFamilyStep` (named `robust`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from etilc_ros.laws.base import TrialGrid, saturate
from etilc_ros.laws.etilc import EtilcFamilyStep, EtilcGains, EtilcLaw
from etilc_ros.laws.reference import Reference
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
        reference: Reference,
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

    def _family_step(self, gains: EtilcGains, dt: float) -> EtilcFamilyStep:
        return dataclasses.replace(super()._family_step(gains, dt), nu=self.robust.nu, gamma4=self.robust.gamma4)

    def _d_previous_at(self, j: int) -> Vector:
        return self._d_previous[j]
