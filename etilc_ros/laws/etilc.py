"""Error-tracking adaptive ILC: control law (13), combined law (14), difference law (15).

Per sample, with the desired error trajectory of eqs. (4)-(6):

    z = q~ - q~d,  s = dz + lambda z                                   (7)
    dq_z = dq_d + dq~d - lambda z,  ddq_z = ddq_d + ddq~d - lambda dz   (after (9))
    tau = -gamma1 s + Phi theta_k + W eta_k                             (13)
    (1 - mu) dtheta_k = -gamma2 Phi^T s + mu (theta_{k-1} - theta_k),
        theta_k(0) = theta_{k-1}(T), theta_{-1} = 0                     (14)
    eta_k = sat(eta_{k-1}) - gamma3 W^T s,  eta_{-1} = 0                (15)

At 1 kHz the laws are evaluated at the sampled error `s_bar` of `etilc_ros.laws.sampling`
(identical to `s` in `literal` mode). (14) is integrated exactly over each held sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from etilc_ros.laws.base import LearningLaw, TrialGrid, saturate
from etilc_ros.laws.error_trajectory import DesiredErrorTrajectory, desired_error_trajectory, quintic_basis
from etilc_ros.laws.reference import Reference
from etilc_ros.laws.sampling import SamplingConfig, implicit_error
from etilc_ros.params import table_default
from etilc_sim.model import Matrix, RegressorModel, Vector


@dataclass(frozen=True)
class EtilcGains:
    """The section VI gains: t_eps = 0.6, lambda = 5, gamma1 = 5, gamma2 = 2, gamma3 = 2,
    mu = 0.9, eta_bar = 30."""

    t_eps_s: float = table_default("trial.t_eps_s")
    lam: float = table_default("gains.lambda")
    gamma1: float = table_default("gains.gamma1")
    gamma2: float = table_default("gains.gamma2")
    gamma3: float = table_default("gains.gamma3")
    mu: float = table_default("gains.mu")
    eta_bar: float = table_default("gains.eta_bar")
    sampling: SamplingConfig = field(default_factory=SamplingConfig)


@dataclass
class TrackingTerms:
    """The error signals of one sample (eq. 7 and the q_z of (9)) and the regressors (49)."""

    s: Vector
    phi: Matrix
    w: Matrix


def reference_terms(r: np.ndarray, dr: np.ndarray, ddr: np.ndarray, lam: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What (7) and (9) take from the reference `r = q_d + q~d` alone, on `(..., n)`: `dr + lambda r` and
    `ddr + lambda dr` (`dq_z = dr + lambda r - lambda q`, `ddq_z = ddr + lambda dr - lambda dq`; `tracking_terms_at`)."""
    return dr + lam * r, ddr + lam * dr


def tracking_terms_at(q: Vector, dq: Vector, lam: float | np.ndarray, s_reference: Vector, a_reference: Vector
                      ) -> tuple[Vector, Vector, Vector]:
    """`(s, dq_z, ddq_z)` at one sample, on `(..., n)` (one arm or a batch), from `reference_terms`'
    `s_reference = dr + lambda r` and `a_reference = ddr + lambda dr`: with `z = q - r`,
    `s = dz + lambda z = dq + lambda q - s_reference` (7) (exactly 0 where q = r, dq = dr), `dq_z = dr - lambda z`
    and `ddq_z = ddr - lambda dz` (after (9))."""
    lam_q = lam * q
    return dq + lam_q - s_reference, s_reference - lam_q, a_reference - lam * dq


def project(s: Vector, y: Matrix) -> Vector:
    """`Y^T s` on `(n,)`, `(n, m)` or with a leading batch axis."""
    return s.dot(y) if s.ndim == 1 else (s[..., None, :] @ y)[..., 0, :]


def regress(y: Matrix, p: Vector) -> Vector:
    """`Y p` on `(n, m)`, `(m,)` or with a leading batch axis."""
    return y.dot(p) if p.ndim == 1 else (y @ p[..., None])[..., 0]


def combined_law_step(y: Matrix, s_bar: Vector, p_previous: Vector, p_rate: Vector | float, p: Vector, n_theta: int,
                      gamma1: float | np.ndarray) -> tuple[Vector, Vector, Vector]:
    """(13) and (15) at one sample with `Y = [Phi | W]`, `p = [theta; eta]` (written in place from
    column n_theta on), on one arm or a batch: `target = p_{k-1} - rate Y^T s_bar` is (15) for eta and
    (14)'s equilibrium (or (19)) for theta; returns `(tau, target, Y^T s_bar)`, `tau = Y p - gamma1 s_bar`."""
    if s_bar.ndim == 1:  # one arm: `dot`, half the cost of `@` on a vector and a small matrix
        projected = s_bar.dot(y)
        target = p_previous - p_rate * projected
        p[n_theta:] = target[n_theta:]
        return y.dot(p) - gamma1 * s_bar, target, projected
    projected = project(s_bar, y)
    target = p_previous - p_rate * projected
    p[..., n_theta:] = target[..., n_theta:]
    return regress(y, p) - gamma1 * s_bar, target, projected


def advance_toward(theta: Vector, equilibrium: Vector, decay: float | np.ndarray) -> None:
    """(14) over one held sample, exactly and in place: theta <- equilibrium + decay (theta - equilibrium)."""
    theta -= equilibrium
    theta *= decay
    theta += equilibrium


def transposed(y: Matrix) -> Matrix:
    """`Y^T` of `(n, m)`, or of each `(n, m)` of a batch `(B, n, m)`."""
    return y.T if y.ndim == 2 else y.transpose(0, 2, 1)


def scaled(gain: float | np.ndarray, matrix: Matrix) -> Matrix:
    """`gain * matrix` for a float gain or a per-trial column `(B, 1)` against `(B, n, n)`."""
    return gain[..., None] * matrix if np.ndim(gain) == 2 else gain * matrix


@dataclass(frozen=True)
class EtilcFamilyStep:
    """The per-sample law of etilc (13)-(15) and of its variants, robust (57)-(60),
    iteration_domain (19) and time_domain (20), written once for one arm and for a batch.

    The gains are floats (one arm) or columns `(B, 1)` (a batch whose trials' gains differ);
    `p_rate` is the rate on `Y^T s_bar` of `[theta; eta]`, `(m,)` or `(B, m)`: gamma2/mu on theta
    (14) (gamma2 for (19)) and gamma3 on eta (15). `c = dt / m_lb` of the sampled error
    (`etilc_ros.laws.sampling`), None in `literal` mode.
    """

    name: str
    n_theta: int
    gamma1: float | np.ndarray
    gamma2: float | np.ndarray
    gamma3: float | np.ndarray
    p_rate: np.ndarray
    c: float | np.ndarray | None
    theta_decay: float | np.ndarray  # exp(-mu / (1 - mu) dt) of (14)
    time_rate: float | np.ndarray  # dt gamma2 of (20)
    nu: float | np.ndarray = 1.0  # of (57), robust only
    gamma4: float | np.ndarray = 0.0  # of (60), robust only

    def torque(self, y: Matrix, s: Vector, p: Vector, p_previous: Vector, d_previous: Vector | None
               ) -> tuple[Vector, Vector, Vector, Vector | None]:
        """At one sample with `Y = [Phi | W]` and `s` (7): `(tau, Y^T s_bar, target, d_hat)`, `p = [theta; eta]`
        written in place where the law learns within the sample (eta; theta too for (19)).

        The sampled error takes the same-sample feedback `K = gamma1 I + gamma3 W W^T` (13),
        `+ gamma2 Phi Phi^T` for (19), `+ diag(d^_{k-1} / nu)` for (57)'s boundary layer."""
        nt, name = self.n_theta, self.name
        if self.c is None:
            s_bar = s
        else:
            w = y[..., nt:]
            ww, weight = w @ transposed(w), self.gamma3
            if name == "iteration_domain":
                phi = y[..., :nt]
                ww, weight = scaled(self.gamma2, phi @ transposed(phi)) + scaled(weight, ww), 1.0
            diagonal = self.gamma1 if d_previous is None else self.gamma1 + d_previous / self.nu
            s_bar = implicit_error(self.c, ww, weight, diagonal, s)
        learned = 0 if name == "iteration_domain" else nt  # (19) learns theta within the sample, as (15) eta
        tau, target, projected = combined_law_step(y, s_bar, p_previous, self.p_rate, p, learned, self.gamma1)  # (13)-(15)
        d_hat = None
        if d_previous is not None:
            d_hat = d_previous + self.gamma4 * np.abs(s_bar)  # (60)
            tau = tau - d_hat * saturate(s_bar / self.nu, 1.0)  # (57)
        return tau, projected, target, d_hat

    def advance(self, p: Vector, projected: Vector, target: Vector) -> None:
        """theta over the held sample, in place: (14) exactly, or (20) with `projected = Y^T s_bar` (its
        first n_theta columns are `Phi^T s_bar`); (19) has learned it already. (14) is applied to the
        whole `p`: its eta part equals the target's (written by `torque`), so it stays as it is."""
        if self.name == "time_domain":
            nt = self.n_theta
            p[..., :nt] -= self.time_rate * projected[..., :nt]  # (20)
        elif self.name != "iteration_domain":
            advance_toward(p, target, self.theta_decay)  # (14)


class EtilcLaw(LearningLaw):
    """The paper's scheme, eqs. (13)-(16); memory `theta` (n_theta) and `eta` (n_eta)."""

    name = "etilc"
    tracks_s = True

    def __init__(
        self, *, model: RegressorModel, reference: Reference, grid: TrialGrid, gains: EtilcGains
    ) -> None:
        self.model = model
        self.gains = gains
        super().__init__(reference=reference, grid=grid, n_joints=model.n_joints)
        self._theta_decay = math.exp(-gains.mu / (1.0 - gains.mu) * grid.dt_s)
        self._error_trajectory: DesiredErrorTrajectory | None = None
        self._n_theta = model.n_theta
        # [theta_k(t); eta_k(t)]: the parameters of (13) in one vector (theta advanced in place)
        self._p = np.zeros(model.n_theta + model.n_eta)
        self._theta = self._p[: model.n_theta]
        self._theta_previous = self.memory.signals["theta"]
        self._eta_previous = self.memory.signals["eta"]
        self._stacked_regressor = model.stacked_regressor
        self._family = self._family_step(gains, grid.dt_s)

    def _family_step(self, gains: EtilcGains, dt: float) -> EtilcFamilyStep:
        """The per-sample law of this variant (`EtilcFamilyStep`) with this law's gains."""
        # the rates on [Phi^T s; W^T s]: gamma2/mu for theta (14) (gamma2 for (19)), gamma3 for eta (15)
        theta_rate = gains.gamma2 if self.name == "iteration_domain" else gains.gamma2 / gains.mu
        p_rate = np.concatenate((np.full(self.model.n_theta, theta_rate), np.full(self.model.n_eta, gains.gamma3)))
        return EtilcFamilyStep(
            self.name, self.model.n_theta, gains.gamma1, gains.gamma2, gains.gamma3, p_rate,
            None if gains.sampling.mode == "literal" else dt / gains.sampling.inertia_bound_kgm2,
            self._theta_decay, dt * gains.gamma2)

    def signal_sizes(self) -> dict[str, int]:
        return {"theta": self.model.n_theta, "eta": self.model.n_eta}

    @property
    def error_trajectory(self) -> DesiredErrorTrajectory:
        """q~d of the running iteration (eqs. 4-6)."""
        if self._error_trajectory is None:
            raise RuntimeError("no iteration started")
        return self._error_trajectory

    def _prepare(self) -> None:
        # theta_{k-1}(t) of (14) and sat(eta_{k-1}(t)) of (15) on the whole grid, once per iteration
        self._theta_previous = self.memory.signals["theta"]
        self._eta_previous = saturate(self.memory.signals["eta"], self.gains.eta_bar)
        self._p_previous = np.hstack((self._theta_previous, self._eta_previous))
        # what this iteration learns, [theta(t_j), eta(t_j)] per row; the memory's signals are views
        self._learned = np.hstack([self._current[k] for k in ("theta", "eta")])
        self._current["theta"] = self._learned[:, : self._n_theta]
        self._current["eta"] = self._learned[:, self._n_theta :]
        # from t_eps on the desired error trajectory is zero, so r = q_d there whatever q0 is:
        # s and [dq_z, ddq_z] of every sample are known now; `_begin` overwrites those before t_eps
        self._s_reference, self._a_reference = reference_terms(*self._reference_on_grid, self.gains.lam)
        self._times = self.grid.times()
        self._n_blend = int(np.count_nonzero(self._times < self.gains.t_eps_s))
        self._blend_basis = quintic_basis(self._times[: self._n_blend])  # q~d of any q0 by three products

    def _begin(self, q0: Vector, dq0: Vector) -> None:
        qd, dqd, _ = self.reference.evaluate(0.0)
        self._error_trajectory = desired_error_trajectory(q0 - qd, dq0 - dqd, self.gains.t_eps_s)
        self._p[:] = 0.0
        self._theta[:] = self.memory.signals["theta"][-1]  # theta_k(0) = theta_{k-1}(T)
        self._put_blend_on_grid()

    def _put_blend_on_grid(self) -> None:
        """q~d, dq~d, ddq~d of this iteration on the samples before t_eps (eqs. 4-6), by the grid's
        quintic basis (three small products, a few microseconds: sample 0 costs about what any
        sample costs), and with r = q_d + q~d there the reference's terms of (7) and (9):
        s = dq + lambda q - (dr + lambda r), dq_z = dr + lambda r - lambda q, ddq_z = ddr + lambda dr - lambda dq."""
        n = self._n_blend
        self._error_blend = e_d, de_d, dde_d = self.error_trajectory.blend.on_basis(self._blend_basis)
        qd, dqd, ddqd = (x[:n] for x in self._reference_on_grid)
        self._s_reference[:n], self._a_reference[:n] = reference_terms(qd + e_d, dqd + de_d, ddqd + dde_d, self.gains.lam)

    def tracking_terms(self, t: float, q: Vector, dq: Vector) -> TrackingTerms:
        """s_k (7) and Phi_k, W_k (49) at the sample (t, q, dq)."""
        qd, dqd, ddqd = self.reference.evaluate(t)
        e_d, de_d, dde_d = self.error_trajectory.evaluate(t)
        return self._terms(q, dq, qd, dqd, ddqd, e_d, de_d, dde_d)

    def _tracking_terms_at(self, j: int, q: Vector, dq: Vector) -> TrackingTerms:
        """`tracking_terms` at sample j of the grid, with q_d and q~d looked up (the same numbers)."""
        qd, dqd, ddqd = self._reference_on_grid
        if j < self._n_blend:
            e_d, de_d, dde_d = (x[j] for x in self._error_blend)
        else:
            e_d = de_d = dde_d = np.zeros(self.n_joints)  # q~d is zero from t_eps on
        return self._terms(q, dq, qd[j], dqd[j], ddqd[j], e_d, de_d, dde_d)

    def _terms(
        self, q: Vector, dq: Vector, qd: Vector, dqd: Vector, ddqd: Vector, e_d: Vector, de_d: Vector, dde_d: Vector
    ) -> TrackingTerms:
        lam = self.gains.lam
        z = q - qd - e_d
        dz = dq - dqd - de_d
        lam_z = lam * z
        dqz = dqd + de_d - lam_z
        ddqz = ddqd + dde_d - lam * dz
        phi, w = self.model.regressors(q, dq, dqz, ddqz)
        return TrackingTerms(s=dz + lam_z, phi=phi, w=w)

    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        """(7) and the law of `EtilcFamilyStep` at sample j, with the stacked regressor `Y = [Phi | W]`
        and the stacked parameters `p = [theta; eta]`, so each equation is one array operation
        whatever n: `Y^T s_bar` gives both `Phi^T s_bar` (14) and `W^T s_bar` (15); the torque is `Y p`."""
        s, dq_z, ddq_z = tracking_terms_at(q, dq, self.gains.lam, self._s_reference[j], self._a_reference[j])  # (7), (9)
        self._accumulate_s(j, s, dt)  # what the proof tracks: the integral of s^T s
        y = self._stacked_regressor(q, dq, dq_z, ddq_z)
        p = self._p
        family = self._family
        tau, projected, target, d_hat = family.torque(y, s, p, self._p_previous[j], self._d_previous_at(j))
        self._learned[j] = p
        if d_hat is not None:
            self._current["d_hat"][j] = d_hat
        family.advance(p, projected, target)
        return tau

    def _d_previous_at(self, j: int) -> Vector | None:
        """sat(d^_{k-1}(t_j)) of (60) for the robust law; None for the others."""
        return None
