"""The learning laws for a batch of trials: the per-sample law on arrays with a batch axis.

Each class mirrors its single-trial law in `etilc_ros.laws` formula by formula (the equation
numbers are in those modules). The memory of iteration k is one array per law with the batch
axis second, `(n_samples, B, ...)`; a gain that differs between trials is an array over B,
the others 0-d arrays. Per sample, `torque(j, x)` takes the states `x` (2 n, B) and returns the
torques (B, n) (a view of the law's own trace where it keeps one: the caller copies before writing).

Numpy's cost per call, not the arithmetic, dominates arrays of a few dozen trials: the
regressors of (49) and (55) are written into one array per sample, `R` (B, 2, n), so every
product with them (W W^T, Phi^T s, Phi theta + W eta) is one batched matrix product, and the
laws write the torque and the tracking error into per-iteration traces as they compute them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Sequence

import numpy as np

from etilc_ros.config import ExperimentConfig, initial_theta
from etilc_ros.metrics import sup_norm
from etilc_ros.laws import desired_error_trajectory, quintic_basis, quintic_blend
from etilc_ros.laws.etilc import EtilcFamilyStep, reference_terms, tracking_terms_at
from etilc_ros.laws.qfiltered import apply_q_filter, q_filter_sections

ONE, HALF = np.array(1.0), np.array(0.5)


def per_trial(values: Sequence[float]) -> np.ndarray:
    """A 0-d array when every trial has the same value, else the values (B,). (A 0-d array, not a
    Python float: numpy converts a float in every call, which costs more than the arithmetic.)"""
    if all(v == values[0] for v in values):
        return np.array(float(values[0]))
    return np.asarray(values, dtype=float)


def column(value: np.ndarray) -> np.ndarray:
    """A per-trial array as a column (B, 1), to broadcast against (B, n); a 0-d array stays one."""
    return value[:, None] if value.ndim == 1 else value


def rows(value: np.ndarray, n_trials: int) -> np.ndarray:
    """A per-trial value for both joints, (2, B); a 0-d array stays one."""
    return np.broadcast_to(value, (2, n_trials)).copy() if value.ndim == 1 else value


def _solve_sampled(a00: np.ndarray, a01: np.ndarray, a11: np.ndarray, s1: np.ndarray, s2: np.ndarray,
                   out: np.ndarray) -> None:
    """`s_bar = A^-1 s` for the symmetric `A = I + (dt / m_lb) K` by Cramer's rule (etilc_ros.laws.sampling),
    into out (B, 2)."""
    sub, mul = np.subtract, np.multiply
    det = sub(mul(a00, a11), mul(a01, a01))
    np.divide(sub(mul(a11, s1), mul(a01, s2)), det, out=out[:, 0])
    np.divide(sub(mul(a00, s2), mul(a01, s1)), det, out=out[:, 1])


class BatchLaw(ABC):
    """Lifecycle of `etilc_ros.laws.base.LearningLaw`, for B trials that never skip a sample."""

    name: str
    tracks_s = False
    #: the axis of the joints in the torque trace, (n_samples, B, 2) or (n_samples, 2, B)
    tau_joint_axis = 2

    def __init__(self, configs: Sequence[ExperimentConfig]) -> None:
        shared = configs[0].shared
        self.n_trials = len(configs)
        self.grid = shared.grid
        self.dt = shared.grid.dt_s
        self.n_ticks = shared.grid.n_ticks
        self.times = shared.grid.times()
        self.qd, self.dqd, self.ddqd = shared.reference.sample(self.times)
        self.reference = shared.reference
        self.geometry = shared.geometry
        self.s_sq_integral: np.ndarray | None = None

    def start_traces(self) -> None:
        """Per iteration: `error` (n_samples, 2, B), q minus the law's reference (q_d itself from t_eps on,
        exactly), and `tau`, the torques; both written by the per-sample law."""
        n, b, nj = self.grid.n_samples, self.n_trials, self.qd.shape[1]
        self.error = np.empty((n, nj, b))
        self.tau = np.empty((n, b, nj) if self.tau_joint_axis == 2 else (n, nj, b))

    def figures(self, j_eps: int) -> tuple[np.ndarray, np.ndarray]:
        """J_k (max over t_j >= t_eps of |q~1| + |q~2|, etilc_ros.metrics) and max |tau| per trial; NaN is kept."""
        error = np.abs(self.error[j_eps:])
        return np.max(np.sum(error, axis=1), axis=0), np.max(np.abs(self.tau), axis=(0, self.tau_joint_axis))

    @abstractmethod
    def start_iteration(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Measured initial states (2, B) of iteration k."""

    @abstractmethod
    def torque(self, j: int, x: np.ndarray) -> np.ndarray:
        """The torques (B, n) at sample j, from the states x (2 n, B)."""

    @abstractmethod
    def end_iteration(self) -> None:
        """Commit the memory of iteration k."""

    def norms(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """`max_t |theta_k(t)|` and `max_t |eta_k(t)|` per trial (None where the law has no such signal)."""
        return None, None

    def _integrate_s(self, s: np.ndarray) -> np.ndarray:
        """sum_{j<N} s^T s dt from the trace of s (n_samples, n, B): samples 0..N-1 are held, t = T is not."""
        held = s[:-1]
        return np.sum(held * held, axis=(0, 1)) * self.dt


class BatchEtilc(BatchLaw):
    """etilc (13)-(15), robust (57)-(60), iteration_domain (19) and time_domain (20) on any arm:
    the per-sample kernels of `etilc_ros.laws.etilc` on arrays with a leading batch axis, the
    regressor of the arm's model in its batch form (`stacked_regressor` on `(B, n)`).

    Memory: `[theta | eta]` (n_samples, B, m) and for robust `d_hat` (n_samples, B, n).
    """

    tracks_s = True

    def __init__(self, configs: Sequence[ExperimentConfig], name: str) -> None:
        super().__init__(configs)
        self.name = name
        model = configs[0].shared.geometry
        self.model = model
        n, b, nj = self.grid.n_samples, self.n_trials, model.n_joints
        self.n_joints, self.n_theta = nj, model.n_theta
        m = model.n_theta + model.n_eta
        gains = [c.controller.gains for c in configs]
        self.t_eps = configs[0].shared.t_eps_s
        self.blend_basis = quintic_basis(self.times[self.times < self.t_eps])
        self.lam = per_trial([g.lam for g in gains])  # against (n, B): the per-sample signals are joint-major
        mu = np.array([g.mu for g in gains])
        gamma2 = np.array([g.gamma2 for g in gains])[:, None]
        gamma3 = np.array([g.gamma3 for g in gains])[:, None]
        nt = model.n_theta
        theta_rate = gamma2 if name == "iteration_domain" else gamma2 / mu[:, None]
        p_rate = np.hstack((np.broadcast_to(theta_rate, (b, nt)), np.broadcast_to(gamma3, (b, model.n_eta))))
        self.robust = name == "robust"
        extra = {}
        if self.robust:
            robust = [c.controller.robust for c in configs]
            extra = {"nu": column(per_trial([r.nu for r in robust])), "gamma4": column(per_trial([r.gamma4 for r in robust]))}
            self.d_bar = np.array([r.d_bar for r in robust])[None, :, None]
            self.memory_d = np.zeros((n, b, nj))
        literal = gains[0].sampling.mode == "literal"
        self.family = EtilcFamilyStep(  # the single law's per-sample law, on (B, ...) arrays
            name, nt, column(per_trial([g.gamma1 for g in gains])), column(per_trial([g.gamma2 for g in gains])),
            column(per_trial([g.gamma3 for g in gains])), p_rate,
            None if literal else column(per_trial([self.dt / g.sampling.inertia_bound_kgm2 for g in gains])),
            column(per_trial(list(np.exp(-mu / (1.0 - mu) * self.dt)))),
            column(per_trial([self.dt * g.gamma2 for g in gains])), **extra)
        self.eta_bar = np.array([g.eta_bar for g in gains])[None, :, None]
        self.memory = np.zeros((n, b, m))
        self._buffers: dict[str, np.ndarray] = {}  # `_kept`
        for i, config in enumerate(configs):  # theta_{-1} of (14): theta0, as `make_law` sets it
            theta0 = initial_theta(config.controller, config.shared)
            if theta0 is not None:
                self.memory[:, i, :nt] = theta0
        self.iteration_domain, self.time_domain = name == "iteration_domain", name == "time_domain"

    def start_iteration(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        nj, b = self.n_joints, self.n_trials
        shape = (self.grid.n_samples, nj, b)
        # (4)-(6) of every trial on the samples before t_eps, as the single law puts them on its grid
        # (`EtilcLaw._put_blend_on_grid`: the grid's quintic basis), zero from t_eps on
        e0, de0 = q0 - self.qd[0][:, None], dq0 - self.dqd[0][:, None]
        e_d, de_d, dde_d = (np.zeros(shape) for _ in range(3))
        n_blend = self.blend_basis[0].shape[0]
        for i in range(b):
            parts = desired_error_trajectory(e0[:, i], de0[:, i], self.t_eps).blend.on_basis(self.blend_basis)
            for grid, part in zip((e_d, de_d, dde_d), parts):
                grid[:n_blend, :, i] = part
        # r = q_d + q~d of every trial (n_samples, n, B), and what (7), (9) take from it
        self._r = self.qd[:, :, None] + e_d
        self._s_reference, self._a_reference = reference_terms(
            self._r, self.dqd[:, :, None] + de_d, self.ddqd[:, :, None] + dde_d, self.lam)
        memory, nt = self.memory, self.n_theta
        # [theta_{k-1} | sat(eta_{k-1})] into the buffer kept from the last iteration (the Panda's memory
        # is about 50 MB: a new array per iteration costs its page faults again)
        previous = self.p_previous = self._kept("p_previous", memory)
        previous[:, :, :nt] = memory[:, :, :nt]
        np.minimum(np.maximum(memory[:, :, nt:], -self.eta_bar, out=previous[:, :, nt:]), self.eta_bar,
                   out=previous[:, :, nt:])
        if self.robust:
            self.d_previous = np.minimum(np.maximum(self.memory_d, -self.d_bar), self.d_bar)
            self.current_d = self.memory_d.copy()
        # every sample of the iteration writes its row of `current` (`torque` runs for j = 0..N): the
        # memory replaced at the last commit holds it, nothing is copied
        self.current = self._kept("current", memory)
        self.p = np.zeros((b, memory.shape[2]))
        self.p[:, :self.n_theta] = memory[-1, :, :self.n_theta]  # theta_k(0) = theta_{k-1}(T)
        self.start_traces()
        self.s_trace = np.empty((self.grid.n_samples, nj, b))
        self.s_sq_integral = None
        # what `torque` reads, looked up once per iteration rather than once per sample
        self._hot = (nj, self.lam, self._s_reference, self._a_reference, self.s_trace, self._r, self.error,
                     self.model.stacked_regressor, self.family, self.p, self.p_previous,
                     self.d_previous if self.robust else None, self.current, self.tau, self.n_ticks)

    def torque(self, j: int, x: np.ndarray) -> np.ndarray:
        (nj, lam, s_reference, a_reference, s_trace, r, error, stacked_regressor, family, p, p_previous, d_previous,
         current, tau_trace, n_ticks) = self._hot
        q, dq = x[:nj], x[nj:]  # (n, B): the elementwise terms on joint-major rows
        s, dq_z, ddq_z = tracking_terms_at(q, dq, lam, s_reference[j], a_reference[j])  # (7), (9)
        s_trace[j] = s
        np.subtract(q, r[j], out=error[j])
        y = stacked_regressor(q.T, dq.T, dq_z.T, ddq_z.T)  # (B, n, m)
        tau, projected, target, d_hat = family.torque(y, s.T, p, p_previous[j], None if d_previous is None else d_previous[j])
        if d_hat is not None:
            self.current_d[j] = d_hat
        current[j] = p
        tau_trace[j] = tau
        if j < n_ticks:  # theta_k(t_{j+1}); t = T is not held
            family.advance(p, projected, target)
        return tau

    def end_iteration(self) -> None:
        self._buffers["current"], self.memory = self.memory, self.current  # the old memory: the next `current`
        if self.robust:
            self.memory_d = self.current_d
        self.s_sq_integral = self._integrate_s(self.s_trace)

    def _kept(self, name: str, like: np.ndarray) -> np.ndarray:
        """The per-iteration array `name`, shaped as `like`: the one kept from before, else a new one."""
        buffer = self._buffers.get(name)
        if buffer is None or buffer.shape != like.shape:
            buffer = self._buffers[name] = np.empty_like(like)
        return buffer

    def norms(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        return sup_norm(self.memory[:, :, :self.n_theta]), sup_norm(self.memory[:, :, self.n_theta:])


class BatchFeedforward(BatchLaw):
    """ptype (50), pdtype and qfiltered: a learned torque plus a feedback on the current error.

    Memory (n_samples, 2, B): the last trial's torque (ptype) or the next feedforward u_{k+1}.
    With `error = q - q_d = -e`, `u + K e` is computed as `u - K error` (the same floating-point result).
    """

    tau_joint_axis = 1

    def __init__(self, configs: Sequence[ExperimentConfig], name: str) -> None:
        super().__init__(configs)
        self.name = name
        n, b = self.grid.n_samples, self.n_trials

        def gains(values: list[tuple[float, ...]]) -> np.ndarray:
            array = np.asarray(values, dtype=float).T  # (2, B)
            return array[:, :1] if np.all(array == array[:, :1]) else array

        controllers = [c.controller for c in configs]
        if name == "ptype":
            self.gamma = gains([c.ptype.learning_gain for c in controllers])
        else:
            laws = [c.pdtype if name == "pdtype" else c.qfiltered for c in controllers]
            self.kp = gains([g.feedback.kp for g in laws])
            self.kd = gains([g.feedback.kd for g in laws])
            self.lp = gains([g.learning.kp for g in laws])
            self.ld = gains([g.learning.kd for g in laws])
        if name == "qfiltered":
            filters: dict[tuple[float, int], list[int]] = {}
            for i, c in enumerate(controllers):
                filters.setdefault((c.qfiltered.cutoff_hz, c.qfiltered.order), []).append(i)
            self.filters = [(q_filter_sections(cutoff, order, self.dt), trials)
                            for (cutoff, order), trials in filters.items()]
        self.n_joints = nj = self.qd.shape[1]
        self.memory = np.zeros((n, nj, b))
        self._qd = list(self.qd[:, :, None])
        self._dqd = list(self.dqd[:, :, None])

    def start_iteration(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        self.current = self.memory.copy()
        self.start_traces()

    def torque(self, j: int, x: np.ndarray) -> np.ndarray:
        sub, mul = np.subtract, np.multiply
        nj = self.n_joints
        error = sub(x[:nj], self._qd[j], out=self.error[j])  # q - q_d = -e
        u = self.memory[j]
        if self.name == "ptype":
            tau = sub(u, mul(self.gamma, error), out=self.current[j])  # (50)
            self.tau[j] = tau
        else:
            rate_error = sub(x[nj:], self._dqd[j])  # dq - dq_d = -de
            sub(sub(u, mul(self.lp, error)), mul(self.ld, rate_error), out=self.current[j])  # u + Lp e + Ld de
            tau = sub(sub(u, mul(self.kp, error)), mul(self.kd, rate_error), out=self.tau[j])  # u + Kp e + Kd de
        return tau.T

    def end_iteration(self) -> None:
        if self.name == "qfiltered":
            for sections, trials in self.filters:
                self.current[:, :, trials] = apply_q_filter(sections, self.current[:, :, trials])
        self.memory = self.current


class BatchRectified(BatchLaw):
    """Comparison B, (51)-(55); memory `theta` (n_samples, B, 3); W_r with the g/l1 columns of `gravity_mps2`."""

    tracks_s = True

    def __init__(self, configs: Sequence[ExperimentConfig], gravity_mps2: float) -> None:
        super().__init__(configs)
        self.name = "rectified"
        n, b = self.grid.n_samples, self.n_trials
        gains = [c.controller.rectified for c in configs]
        self.t_eps = gains[0].t_eps_s
        self.filtered = gains[0].reference_velocity == "filtered"
        self.literal = gains[0].sampling.mode == "literal"
        self.lam = rows(per_trial([g.lam for g in gains]), b)
        self.gamma4 = per_trial([g.gamma4 for g in gains])
        self.gamma4_col = column(self.gamma4)
        self.gamma5 = per_trial([g.gamma5 for g in gains])
        self.gamma5_col = column(self.gamma5)
        self.c = per_trial([self.dt / g.sampling.inertia_bound_kgm2 for g in gains])
        self.theta_bar = np.array([g.theta_bar for g in gains])[None, :, None]
        self.memory = np.zeros((n, b, 3))
        self.R = np.zeros((b, 2, 3))
        self.RT = self.R.transpose(0, 2, 1)
        self.s_bar = np.zeros((b, 2))
        self.l1, self.g = self.geometry.l1_m, gravity_mps2

    def start_iteration(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        t_eps = self.t_eps
        rectifying = self.times < t_eps  # (53)-(54): the blend on [0, t_eps), q_d after
        qd_e, dqd_e, ddqd_e = self.reference.evaluate(t_eps)
        b = self.n_trials
        ends = [np.repeat(v, b) for v in (qd_e, dqd_e, ddqd_e)]  # joint-major, like q0.ravel()
        blends = quintic_blend(q0.ravel(), dq0.ravel(), t_eps, *ends).sample(self.times)
        parts = []
        for blend, ref in zip(blends, (self.qd, self.dqd, self.ddqd)):
            parts.append(np.where(rectifying[:, None, None], blend.reshape(-1, 2, b), ref[:, :, None]))
        self._qr, self._dqr, self._ddqr = parts
        self.theta_previous = np.minimum(np.maximum(self.memory, -self.theta_bar), self.theta_bar)
        self.current = self.memory.copy()
        self.start_traces()
        self.s_trace = np.empty((self.grid.n_samples, 2, self.n_trials))
        self.s_sq_integral = None

    def torque(self, j: int, x: np.ndarray) -> np.ndarray:
        lam, R, sub, add, mul = self.lam, self.R, np.subtract, np.add, np.multiply
        c2, s2 = np.cos(x[1]), np.sin(x[1])
        e = sub(x[0:2], self._qr[j], out=self.error[j])
        de = sub(x[2:4], self._dqr[j])
        s = add(de, mul(lam, e), out=self.s_trace[j])
        db, acc = self._dqr[j], self._ddqr[j]
        if self.filtered:  # the Slotine-Li reference velocity
            db, acc = sub(db, mul(lam, e)), sub(acc, mul(lam, de))
        a1, a2, db1, db2, v1, v2 = acc[0], acc[1], db[0], db[1], x[2], x[3]
        # W_r of (55), as TwoLinkGeometry.lumped_regressor
        R[:, 0, 0] = a1
        a12 = add(a1, a2, out=R[:, 0, 1])
        R[:, 1, 1] = a12
        sub(sub(add(mul(mul(2.0, a1), c2), mul(a2, c2)), mul(mul(v2, db1), s2)), mul(mul(add(v1, v2), db2), s2),
            out=R[:, 0, 2])
        add(mul(mul(v1, db1), s2), mul(a1, c2), out=R[:, 1, 2])
        if self.g != 0.0:
            gl = self.g / self.l1
            c1, c12 = np.cos(x[0]), np.cos(x[0] + x[1])
            R[:, 0, 0] += gl * c1
            R[:, 0, 2] += gl * c12
            R[:, 1, 2] += gl * c12
        s_bar = self.s_bar
        if self.literal:
            s_bar[:] = s.T
        else:
            k = R @ self.RT
            gamma5, gamma4, c = self.gamma5, self.gamma4, self.c
            _solve_sampled(c * (k[:, 0, 0] * gamma5 + gamma4) + ONE, c * (k[:, 0, 1] * gamma5),
                           c * (k[:, 1, 1] * gamma5 + gamma4) + ONE, s[0], s[1], s_bar)
        theta = sub(self.theta_previous[j], mul(self.gamma5_col, (s_bar[:, None, :] @ R)[:, 0, :]),
                    out=self.current[j])  # (52)
        tau = sub((R @ theta[:, :, None])[:, :, 0], mul(self.gamma4_col, s_bar), out=self.tau[j])  # (51)
        return tau

    def end_iteration(self) -> None:
        self.memory = self.current
        self.s_sq_integral = self._integrate_s(self.s_trace)

    def norms(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        return sup_norm(self.memory), None


def make_batch_law(name: str, configs: Sequence[ExperimentConfig], rectified_gravity_mps2: float) -> BatchLaw:
    """The vectorized form of law `name` for trials with these configs (the law's gains may differ)."""
    if name in ("etilc", "robust", "iteration_domain", "time_domain"):
        return BatchEtilc(configs, name)
    if name in ("ptype", "pdtype", "qfiltered"):
        return BatchFeedforward(configs, name)
    if name == "rectified":
        return BatchRectified(configs, rectified_gravity_mps2)
    raise ValueError(f"no vectorized form of law {name!r}")
