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
        self._weights = (None, np.array(0.5 * h), np.array(0.5 * h), np.array(h))  # RK4: x + w * d_(stage - 1)
        self._sixth, self._two = np.array(h / 6.0), np.array(2.0)
        # per stage buffer: itself, q2, dq1, dq2, ddq1, ddq2 (rows), rows 0-3 (the stage input), rows 2-5 (its derivative)
        self._views = [(b, b[1], b[2], b[3], b[4], b[5], b[0:4], b[2:6]) for b in self._buffers]
        self._linear = np.zeros((4, n_trials))
        self._rows = tuple(self._linear[m] for m in range(4))

    def reset(self, q0: np.ndarray, dq0: np.ndarray, phases: np.ndarray) -> None:
        """States (2, B) and disturbance phases (2, B) at t = 0."""
        self.x[0:2] = q0
        self.x[2:4] = dq0
        self._phases = np.asarray(phases, dtype=float)

    def step(self, j: int, tau1: np.ndarray, tau2: np.ndarray, c2: np.ndarray, s2: np.ndarray) -> None:
        """Hold the torque of sample j over one period; `c2, s2` = cos, sin of the current q2.

        Per RK4 stage: the stage input (rows 0-3 of its buffer), then eq. (48) solved for ddq into
        rows 4-5. The views of the buffers' rows are made once (`_views`): a slice costs a call too.
        """
        if self._disturbed:
            t = j * self.integrator.dt_s
            d = self._amplitude * np.sin(2.0 * np.pi * self.disturbance.frequency_hz * t + self._phases)
            tau1, tau2 = tau1 + d[0], tau2 + d[1]
        add, sub, mul, divide, cos, sin = np.add, np.subtract, np.multiply, np.divide, np.cos, np.sin
        x, weights, stages, linear, (f1, f2, r, schur1) = self.x, self._weights, self._views, self._linear, self._rows
        payload_rate, gravity = self._payload_rate, self._gravity
        for i, times in enumerate(self._stages[j]):
            for stage, ((buffer, q2, v1, v2, ddq1, ddq2, head, _), weight) in enumerate(zip(stages, weights)):
                if stage > 0:  # the stage input: x + weight * (derivative of the stage before)
                    add(x, mul(weight, stages[stage - 1][7]), out=head)
                    c2, s2 = cos(q2), sin(q2)
                elif i > 0:
                    c2, s2 = cos(q2), sin(q2)
                k0, k1, s0, inv_m22, f3, hh, g1, g2 = times[(0, 1, 1, 2)[stage]]
                add(k0, mul(k1, c2), out=linear)  # f1, f2, r = m12 / m22, schur1
                hs = mul(hh, s2)
                hv2 = mul(hs, v2)
                if payload_rate:  # tau - C dq - F dq
                    b1 = add(tau1, add(mul(v1, sub(add(hv2, hv2), f1)), mul(v2, sub(hv2, f2))))
                    b2 = sub(tau2, add(mul(v1, add(mul(hs, v1), f2)), mul(f3, v2)))
                else:  # tau - C dq
                    b1 = add(tau1, mul(hv2, add(add(v1, v1), v2)))
                    b2 = sub(tau2, mul(mul(hs, v1), v1))
                if gravity:  # - G
                    q1 = buffer[0]
                    g12 = mul(g2, cos(add(q1, q2)))
                    b1 = sub(b1, add(mul(g1, cos(q1)), g12))
                    b2 = sub(b2, g12)
                divide(sub(b1, mul(r, b2)), add(s0, mul(c2, schur1)), out=ddq1)
                sub(mul(b2, inv_m22), mul(r, ddq1), out=ddq2)
            d1, d2, d3, d4 = (view[7] for view in stages)
            add(x, mul(self._sixth, add(add(d1, d4), mul(self._two, add(d2, d3)))), out=x)
