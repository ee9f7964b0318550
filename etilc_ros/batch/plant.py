"""The two-link arm of eq. (48) for a batch of trials: RK4 with the torque held (zero-order hold).

The same dynamics and the same RK4 stages as `etilc_sim.two_link.TwoLinkArm.acceleration2`
and `etilc_sim.integrate.step_zoh`, on arrays of shape (B,): the state is `x` of shape
(4, B), rows `q1, q2, dq1, dq2`. The coefficients that depend on time only (the payload) are
the same for every trial; they are computed once per stage time, when the arm is built.

    M(q2, t) = [[m11a + m11b c2, m12a + m12b c2], [m12a + m12b c2, m22]]  (m22 does not depend on q)
    b = tau - C dq - F dq - G
      = [tau1 + h dq2 (2 dq1 + dq2) - f1 dq1 - f2 dq2 - G1 c1 - G2 c12,
         tau2 - h dq1^2 - f2 dq1 - f3 dq2 - G2 c12],   h = H s2,  f_i = v_i dm_p + dI_p  (F of (48))
    M ddq = b by elimination: r = m12 / m22, schur = m11 - r m12 (quadratic in c2),
    ddq1 = (b1 - r b2) / schur,  ddq2 = b2 / m22 - r ddq1.

Numpy's per-call cost dominates arrays of a few dozen trials, so the formulas are arranged for
few calls, and constants are 0-d arrays (a Python float costs a conversion in every call). The
order of the floating-point operations differs from the single-trial code only by round-off.
"""

from __future__ import annotations

import functools

import numpy as np

from etilc_sim.integrate import IntegratorConfig
from etilc_sim.simulation import SinusoidalDisturbance
from etilc_sim.two_link import TwoLinkArm


def stage_coefficients(arm: TwoLinkArm, t: np.ndarray) -> list[tuple[np.ndarray, ...]]:
    """What the forward dynamics at each time of `t` needs besides the state: `(k0, k1, s0, 1/m22, f3, H, G1, G2)`.

    `k0 + k1 c2` (4, B) gives, in one call, the rows f1, f2 (F of (48)), r = m12 / m22 and
    `schur1` with `schur = m11 - m12^2 / m22 = s0 + c2 schur1`. The scalars are 0-d arrays (views).
    """
    geo, pay = arm.geometry, arm.payload
    l1, l2, g = geo.l1_m, geo.l2_m, geo.gravity_mps2
    half_r2 = 0.5 * pay.radius_m * pay.radius_m
    m_p = pay.mass0_kg + pay.rate_kgps * np.asarray(t, dtype=float)
    i_p = m_p * half_r2
    dm_p = pay.rate_kgps
    di_p = dm_p * half_r2
    ll, l1l2, l2l2 = l1 * l1 + l2 * l2, l1 * l2, l2 * l2
    m11a, m11b = arm.p1 + ll * m_p + i_p, 2.0 * arm.p2 + 2.0 * l1l2 * m_p  # m11 = m11a + m11b c2
    m12a, m12b = arm.p3 + l2l2 * m_p + i_p, arm.p2 + l1l2 * m_p  # m12 = m12a + m12b c2
    m22 = arm.p3 + l2l2 * m_p + i_p
    one = np.ones_like(m_p)
    k0 = np.stack([(ll * dm_p + di_p) * one, (l2l2 * dm_p + di_p) * one, m12a / m22, m11b - 2.0 * m12a * m12b / m22],
                  axis=1)[:, :, None]
    k1 = np.stack([2.0 * l1l2 * dm_p * one, l1l2 * dm_p * one, m12b / m22, -m12b * m12b / m22], axis=1)[:, :, None]
    scalars = np.stack([m11a - m12a * m12a / m22, 1.0 / m22, (l2l2 * dm_p + di_p) * one, arm.p2 + l1l2 * m_p,
                        g / l1 * (arm.p1 - arm.p3) + m_p * g * l1, g / l1 * arm.p2 + m_p * g * l2], axis=1)
    return [(k0[i], k1[i], *(scalars[i, m, ...] for m in range(6))) for i in range(len(m_p))]


@functools.lru_cache(maxsize=8)
def _stages(arm: TwoLinkArm, integrator: IntegratorConfig, n_ticks: int) -> list[list[tuple[tuple[np.ndarray, ...], ...]]]:
    """Per sample j and RK4 sub-step i: the coefficients at t_j + i h, + h/2 and + h."""
    h = integrator.dt_s / integrator.substeps
    starts = np.array([j * integrator.dt_s + i * h for j in range(n_ticks) for i in range(integrator.substeps)])
    at = [stage_coefficients(arm, starts + offset) for offset in (0.0, 0.5 * h, h)]
    per_step = list(zip(*at))
    m = integrator.substeps
    return [per_step[j * m:(j + 1) * m] for j in range(n_ticks)]


class BatchArm:
    """B copies of one arm, each with its own state and disturbance phases.

    The RK4 stage inputs live in four buffers of shape (6, B), rows `q1, q2, dq1, dq2, ddq1, ddq2`:
    each stage writes its accelerations into rows 4-5 of its own buffer, so rows 2-5 are the
    stage's derivative of `[q, dq]` without a copy. `x` (rows 0-3 of the first) is the state.
    """

    def __init__(
        self, arm: TwoLinkArm, integrator: IntegratorConfig, disturbance: SinusoidalDisturbance, n_trials: int,
        n_ticks: int,
    ) -> None:
        self.arm = arm
        self.integrator = integrator
        self.disturbance = disturbance
        self.n_trials = n_trials
        self._buffers = [np.zeros((6, n_trials)) for _ in range(4)]
        self.x = self._buffers[0][0:4]
        self._payload_rate = arm.payload.rate_kgps != 0.0
        self._gravity = arm.geometry.gravity_mps2 != 0.0
        self._disturbed = disturbance.active
        self._amplitude = np.asarray(disturbance.amplitude_nm, dtype=float)[:, None]
        self._phases = np.zeros((2, n_trials))
        h = integrator.dt_s / integrator.substeps
        self._stages = _stages(arm, integrator, n_ticks)  # the same in every iteration
        self._rk4 = tuple(np.array(v) for v in (h, 0.5 * h, h / 6.0, 2.0))

    def reset(self, q0: np.ndarray, dq0: np.ndarray, phases: np.ndarray) -> None:
        """States (2, B) and disturbance phases (2, B) at t = 0."""
        self.x[0:2] = q0
        self.x[2:4] = dq0
        self._phases = np.asarray(phases, dtype=float)

    def _accelerations(self, x: np.ndarray, c: tuple[np.ndarray, ...], u1: np.ndarray, u2: np.ndarray,
                       c2: np.ndarray, s2: np.ndarray) -> None:
        """Rows 4-5 of the stage buffer x (6, B): ddq of eq. (48) at its rows 0-3, torque u held; c2, s2 of x[1]."""
        add, sub, mul = np.add, np.subtract, np.multiply
        k0, k1, s0, inv_m22, f3, hh, g1, g2 = c
        linear = add(k0, mul(k1, c2))
        f1, f2, r, schur1 = linear[0], linear[1], linear[2], linear[3]
        v1, v2 = x[2], x[3]
        hs = mul(hh, s2)
        hv2 = mul(hs, v2)
        if self._payload_rate:  # tau - C dq - F dq
            b1 = add(u1, add(mul(v1, sub(add(hv2, hv2), f1)), mul(v2, sub(hv2, f2))))
            b2 = sub(u2, add(mul(v1, add(mul(hs, v1), f2)), mul(f3, v2)))
        else:  # tau - C dq
            b1 = add(u1, mul(hv2, add(add(v1, v1), v2)))
            b2 = sub(u2, mul(mul(hs, v1), v1))
        if self._gravity:  # - G
            g12 = mul(g2, np.cos(add(x[0], x[1])))
            b1 = sub(b1, add(mul(g1, np.cos(x[0])), g12))
            b2 = sub(b2, g12)
        ddq1 = np.divide(sub(b1, mul(r, b2)), add(s0, mul(c2, schur1)), out=x[4])
        sub(mul(b2, inv_m22), mul(r, ddq1), out=x[5])

    def step(self, j: int, tau1: np.ndarray, tau2: np.ndarray, c2: np.ndarray, s2: np.ndarray) -> None:
        """Hold the torque of sample j over one period; `c2, s2` = cos, sin of the current q2."""
        h, half, sixth, two = self._rk4
        if self._disturbed:
            t = j * self.integrator.dt_s
            d = self._amplitude * np.sin(2.0 * np.pi * self.disturbance.frequency_hz * t + self._phases)
            tau1, tau2 = tau1 + d[0], tau2 + d[1]
        s1, s2b, s3, s4 = self._buffers
        accelerations = self._accelerations
        cos, sin, add, mul = np.cos, np.sin, np.add, np.multiply
        x = self.x
        for i, (c_start, c_half, c_end) in enumerate(self._stages[j]):
            if i > 0:
                c2, s2 = cos(x[1]), sin(x[1])
            accelerations(s1, c_start, tau1, tau2, c2, s2)
            q2 = add(x, mul(half, s1[2:6]), out=s2b[0:4])[1]
            accelerations(s2b, c_half, tau1, tau2, cos(q2), sin(q2))
            q2 = add(x, mul(half, s2b[2:6]), out=s3[0:4])[1]
            accelerations(s3, c_half, tau1, tau2, cos(q2), sin(q2))
            q2 = add(x, mul(h, s3[2:6]), out=s4[0:4])[1]
            accelerations(s4, c_end, tau1, tau2, cos(q2), sin(q2))
            increment = mul(sixth, add(add(s1[2:6], s4[2:6]), mul(two, add(s2b[2:6], s3[2:6]))))
            add(x, increment, out=x)
