"""Comparison B, eqs. (51)-(55): initial-rectification adaptive ILC.

    q_r = xi q^r_k + (1 - xi) q_d, xi = 1 on [0, t_eps), 0 after            (53)-(54)
    s_r = (dq - dq_r) + lambda (q - q_r)
    tau_k = -gamma4 s_r + W_r(q, dq, dq_r, ddq_r) theta_k                     (51)
    theta_k = sat(theta_{k-1}) - gamma5 W_r^T s_r,  theta_{-1} = 0            (52)

q^r_k is the a2 = 0 quintic from `(q_k(0), dq_k(0))` to `(q_d, dq_d, ddq_d)(t_eps)`. The paper
writes `W_r s_rk` in (52); by dimension it is `W_r^T s_rk`. `W_r` (55) is the regressor of a
constant-parameter arm with gravity; on the gravity-free plant (48) its g/l1 columns are left out
(`gravity_columns = "plant"`: the g of the plant, 0 for (48)) or kept as printed, with
g = 9.81 m/s^2 (`"printed"`), which decides whether Comparison B converges (docs/deviations.md).

`reference_velocity = "literal"` evaluates W_r at `(dq_r, ddq_r)` as (51) is printed;
`"filtered"` at the Slotine-Li reference `(dq_r - lambda e, ddq_r - lambda de)`, `e = q - q_r`,
for which `dq - dq_ref = s_r` and the usual Lyapunov argument holds (docs/deviations.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from etilc_ros.laws.base import LearningLaw, TrialGrid, saturate
from etilc_ros.laws.error_trajectory import QuinticBlend, quintic_blend
from etilc_ros.laws.errors import LawError
from etilc_ros.laws.reference import Reference
from etilc_ros.laws.sampling import SamplingConfig
from etilc_ros.params import table_default
from etilc_sim.model import Matrix, Vector


class LumpedRegressorModel(Protocol):
    n_joints: int

    def lumped_regressor(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix: ...


@dataclass(frozen=True)
class RectifiedGains:
    """gamma4 = 5, gamma5 = 2 (the paper); t_eps and lambda as for etilc; theta_bar is not given."""

    t_eps_s: float = table_default("trial.t_eps_s")
    lam: float = table_default("gains.lambda")
    gamma4: float = table_default("rectified.gamma4")
    gamma5: float = table_default("rectified.gamma5")
    theta_bar: float = table_default("rectified.theta_bar")
    reference_velocity: str = table_default("rectified.reference_velocity")
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    gravity_columns: str = table_default("rectified.gravity_columns")

    def __post_init__(self) -> None:
        if self.reference_velocity not in ("literal", "filtered"):
            raise LawError(
                f"rectified.reference_velocity must be 'literal' or 'filtered', got {self.reference_velocity!r}"
            )
        if self.gravity_columns not in ("plant", "printed"):
            raise LawError(f"rectified.gravity_columns must be 'plant' or 'printed', got {self.gravity_columns!r}")


PRINTED_GRAVITY_MPS2 = 9.81  # the g of (55)'s g/l1 columns when they are kept as printed


class RectifiedLaw(LearningLaw):
    """Memory `theta`: the lumped parameter estimate on the sample grid."""

    name = "rectified"
    tracks_s = True  # s_r, the error of Comparison B

    def __init__(
        self, *, model: LumpedRegressorModel, reference: Reference, grid: TrialGrid, gains: RectifiedGains
    ) -> None:
        self.model = model
        self.gains = gains
        self._n_theta = model.lumped_regressor(
            np.zeros(model.n_joints), np.zeros(model.n_joints), np.zeros(model.n_joints), np.zeros(model.n_joints)
        ).shape[1]
        super().__init__(reference=reference, grid=grid, n_joints=model.n_joints)
        self._identity = np.eye(model.n_joints)
        self._gamma4_identity = gains.gamma4 * self._identity
        self._blend: QuinticBlend | None = None
        self._theta_previous = self.memory.signals["theta"]

    def signal_sizes(self) -> dict[str, int]:
        return {"theta": self._n_theta}

    def _prepare(self) -> None:
        # sat(theta_{k-1}(t)) of (52) on the whole grid, once per iteration
        self._theta_previous = saturate(self.memory.signals["theta"], self.gains.theta_bar)
        # q_{k,r}, dq_{k,r}, ddq_{k,r} on the grid: q_d from t_eps on, whatever q0 is; `_begin`
        # writes the blend (53) before t_eps
        self._rectified_on_grid = tuple(r.copy() for r in self._reference_on_grid)
        self._n_blend = int(np.count_nonzero(self.grid.times() < self.gains.t_eps_s))

    def _begin(self, q0: Vector, dq0: Vector) -> None:
        qd, dqd, ddqd = self.reference.evaluate(self.gains.t_eps_s)
        self._blend = quintic_blend(q0, dq0, self.gains.t_eps_s, qd, dqd, ddqd)
        n = self._n_blend
        for rectified, blend in zip(self._rectified_on_grid, self._blend.sample(self.grid.times()[:n])):
            rectified[:n] = blend

    def rectified_reference(self, t: float) -> tuple[Vector, Vector, Vector]:
        """q_{k,r}, its rate and acceleration (53)-(54)."""
        if self._blend is None:
            raise RuntimeError("no iteration started")
        if t < self.gains.t_eps_s:
            return self._blend.evaluate(t)
        return self.reference.evaluate(t)

    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        g = self.gains
        qr_grid, dqr_grid, ddqr_grid = self._rectified_on_grid
        qr, dqr, ddqr = qr_grid[j], dqr_grid[j], ddqr_grid[j]  # rectified_reference(t), looked up
        e, de = q - qr, dq - dqr
        s_r = de + g.lam * e
        if g.reference_velocity == "filtered":
            dqr, ddqr = dqr - g.lam * e, ddqr - g.lam * de
        w_r = self.model.lumped_regressor(q, dq, dqr, ddqr)
        gain = self._gamma4_identity + g.gamma5 * (w_r @ w_r.T)
        s_bar = g.sampling.sampled_error(s_r, gain, dt)
        self._accumulate_s(j, s_r, dt)
        theta = self._theta_previous[j] - g.gamma5 * (w_r.T @ s_bar)
        self._current["theta"][j] = theta
        return -g.gamma4 * s_bar + w_r @ theta
