"""The two-link arm of section VI: dynamics eq. (48), regressors eq. (49), lumped regressor (55).

Constant parameters `theta = [p1, p2, p3]` (link and motor masses and inertias), payload at the
tip of link 2 with `eta(t) = [m_p, I_p, dm_p, dI_p]`. The paper leaves `v3` undefined; its F
matrix implies `v3 = l2^2`. The paper's example has no gravity; `gravity_mps2 > 0` adds the
point-mass gravity consistent with the parameterization (see docs/deviations.md):

    G = (g/l1) [(p1 - p3) cos q1 + p2 cos(q1+q2), p2 cos(q1+q2)]
        + m_p g [l1 cos q1 + l2 cos(q1+q2), l2 cos(q1+q2)].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from functools import partial
from typing import Any, Callable

import numpy as np

from etilc_sim.errors import ModelError
from etilc_sim.integrate import IntegratorConfig, array_weights, rk4
from etilc_sim.model import Matrix, Vector
from etilc_sim.payload import PayloadProfile


def _pair(v: Vector) -> tuple[float, float]:
    """The two joints' values of `v` as floats (one `tolist` for an array)."""
    if type(v) is np.ndarray:
        a, b = v.tolist()
        return a, b
    return float(v[0]), float(v[1])


def _complex_array(real: np.ndarray, imag: np.ndarray) -> np.ndarray:
    """`real + i imag` for arrays."""
    out = np.empty(real.shape, dtype=complex)
    out.real = real
    out.imag = imag
    return out


@dataclass(frozen=True)
class TwoLinkGeometry:
    """What every party knows of the arm: link lengths (m) and gravity (m/s^2).

    This alone defines the regressors of eq. (49); a controller needs nothing else.
    """

    l1_m: float = 1.0
    l2_m: float = 0.6
    gravity_mps2: float = 0.0

    n_joints: int = field(default=2, init=False)
    n_theta: int = field(default=3, init=False)
    n_eta: int = field(default=4, init=False)

    def __post_init__(self) -> None:
        if not (self.l1_m > 0.0 and self.l2_m > 0.0):
            raise ModelError(f"link lengths must be > 0, got l1={self.l1_m}, l2={self.l2_m}")
        if self.gravity_mps2 < 0.0:
            raise ModelError(f"gravity_mps2 must be >= 0, got {self.gravity_mps2}")

    def regressors(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> tuple[Matrix, Matrix]:
        """Phi (2x3) and W (2x4) of eq. (49), evaluated at `(q, dq, dq_z=db, ddq_z=ddb)`: the two
        blocks of `stacked_regressor` (views of it).

        The paper prints `omega_z8 = omega_z6`; Property 3 requires `omega_z8 = omega_z4`
        (the coefficient of dI_p in row 2 of F is `xi_1 + xi_2`), which is what is used.
        """
        y = self.stacked_regressor(q, dq, db, ddb)
        return y[:, :3], y[:, 3:]

    def stacked_regressor(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        """`[Phi | W]` (2x7) of eq. (49) in one array: on floats for one arm (the law's per-sample
        call), or `(B, 2, 7)` for `(B, 2)` inputs (a batch: on the columns, (B,) each, with the
        constants as 0-d arrays); the cells of `regressor_cells` either way, the same numbers."""
        if type(q) is not np.ndarray or q.ndim == 1:
            try:  # one arm's arrays (n,): their floats in one call each
                one = self.regressor_cells(*q.tolist(), *dq.tolist(), *db.tolist(), *ddb.tolist(),
                                           self.regressor_constants, 0.0, math.cos, math.sin)
            except AttributeError:  # other sequences
                one = self.regressor_cells(*_pair(q), *_pair(dq), *_pair(db), *_pair(ddb),
                                           self.regressor_constants, 0.0, math.cos, math.sin)
            return np.array(one)
        shape = q.shape[:-1]
        cells = self.regressor_cells(q[..., 0], q[..., 1], dq[..., 0], dq[..., 1], db[..., 0], db[..., 1],
                                     ddb[..., 0], ddb[..., 1], self.batch_regressor_constants, np.zeros(shape),
                                     np.cos, np.sin)
        out = np.empty(shape + (2, 7))
        n = len(shape)
        out.transpose((n, n + 1, *range(n)))[...] = cells  # the (2, 7) cells of (B,) each, at once
        return out

    @cached_property
    def regressor_constants(self) -> tuple[float, ...]:
        """What eq. (49) takes of the link lengths and gravity, as `regressor_cells` evaluates it:
        `1/2, l1^2 + l2^2, 2 l1 l2, l1 l2, l2^2` and gravity's `(g, g/l1, g l2, l1, l2)` (None without)."""
        l1, l2, g = self.l1_m, self.l2_m, self.gravity_mps2
        return 0.5, l1 * l1 + l2 * l2, 2.0 * l1 * l2, l1 * l2, l2 * l2, (g, g / l1, g * l2, l1, l2) if g != 0.0 else None

    @cached_property
    def batch_regressor_constants(self) -> tuple[np.ndarray, ...]:
        """`regressor_constants` as 0-d arrays (numpy converts a float operand in every call)."""
        *lengths, gravity = self.regressor_constants
        return (*(np.array(v) for v in lengths), None if gravity is None else tuple(np.array(v) for v in gravity))

    def regressor_cells(self, q1, q2, dq1, dq2, db1, db2, a1, a2, k, zero, cos, sin):  # type: ignore[no-untyped-def]
        """The rows of `[Phi | W]` of eq. (49) at `(q, dq, dq_z = db, ddq_z = a)`, on floats (with
        `math.cos, math.sin`, `k = regressor_constants`, `zero = 0.0`) or arrays over a batch (numpy's,
        `batch_regressor_constants`, zeros). `2 a1 c2` is `a1 c2 + a1 c2` (the same number: a
        doubling is exact), and what two cells share is computed once."""
        half, ll_sum, two_l1l2, l1l2, l2l2, gravity = k
        c2, s2 = cos(q2), sin(q2)
        xi1, xi2 = half * (db1 + dq1), half * (db2 + dq2)
        cor1 = dq2 * s2 * db1 + (dq1 + dq2) * s2 * db2
        cor2 = dq1 * s2 * db1
        v1 = ll_sum + two_l1l2 * c2
        v2 = l2l2 + l1l2 * c2
        a12 = a1 + a2
        a1c2 = a1 * c2
        phi00, phi01, phi02 = a1, a1c2 + a1c2 + a2 * c2 - cor1, a2
        phi11 = a1c2 + cor2
        w00 = v1 * a1 + v2 * a2 - l1l2 * cor1
        w10 = v2 * a1 + l2l2 * a2 + l1l2 * cor2
        if gravity is not None:
            g, g_l1, g_l2, l1, l2 = gravity
            c1, c12 = cos(q1), cos(q1 + q2)
            g1, g12 = g_l1 * c1, g_l1 * c12
            phi00, phi01, phi02, phi11 = phi00 + g1, phi01 + g12, phi02 - g1, phi11 + g12
            w00 = w00 + g * (l1 * c1 + l2 * c12)
            w10 = w10 + g_l2 * c12
        xi = xi1 + xi2
        return ((phi00, phi01, phi02, w00, a12, v1 * xi1 + v2 * xi2, xi),
                (zero, phi11, a12, w10, a12, v2 * xi1 + l2l2 * xi2, xi))

    def lumped_regressor(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        """W_r (2x3) of eq. (55) for Comparison B: the arm with a constant lumped payload.

        `W_r theta_r = M ddb + C db + G` with `theta_r = [p1 - p3 + l1^2 m_p,
        p3 + l2^2 m_p + I_p, p2 + l1 l2 m_p]` when the payload is constant. The paper
        writes `dq_{1,k,r}` where the dimension needs `ddq_{1,k,r}` in `w_r1`.
        """
        l1, g = self.l1_m, self.gravity_mps2
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        dq1, dq2 = float(dq[0]), float(dq[1])
        db1, db2 = float(db[0]), float(db[1])
        a1, a2 = float(ddb[0]), float(ddb[1])
        w_r = np.array(
            [
                [a1, a1 + a2, 2.0 * a1 * c2 + a2 * c2 - dq2 * db1 * s2 - (dq1 + dq2) * db2 * s2],
                [0.0, a1 + a2, dq1 * db1 * s2 + a1 * c2],
            ]
        )
        if g != 0.0:
            c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
            w_r[0, 0] += g / l1 * c1
            w_r[0, 2] += g / l1 * c12
            w_r[1, 2] += g / l1 * c12
        return w_r


def payload_terms_48(k: tuple[float, ...], t: float) -> tuple[Any, ...]:
    """What eq. (48) takes of time t alone, from the arm's constants `k` (`TwoLinkArm.dynamics_constants`):
    with the payload mass `m = m_0 + k_1 t`, the mass matrix's `m22 = m22a0 + m22am m`, `m12b = m12b0 + m12bm m`,
    `m11a = m11a0 + m11am m`, `m11b = m11b0 + m11bm m`; F's `f1a, f1b, f2a, f2b, f3`; gravity's
    `G1 = g1a + g1m m`, `G2 = g2a + g2m m` and whether it is on. The same for every arm of a batch, so a
    batch takes them once per RK4 stage time (`TwoLinkArm.batch_payload_terms`)."""
    m0, rate, m11a0, m11am, m11b0, m11bm, m22a0, m22am, m12b0, m12bm, f1a, f1b, f2a, f2b, f3, g1a, g1m, g2a, g2m = k
    m = m0 + rate * t
    return (m22a0 + m22am * m, m12b0 + m12bm * m, m11a0 + m11am * m, m11b0 + m11bm * m, f1a, f1b, f2a, f2b, f3,
            g1a + g1m * m, g2a + g2m * m, g1m != 0.0)


def forward_dynamics_48(terms: Callable[[float], tuple[Any, ...]], cos: Callable[[Any], Any],  # type: ignore[no-untyped-def]
                        sin: Callable[[Any], Any], pair: Callable[[Any, Any], Any], tau1, tau2, t: float, q, dq):
    """Eq. (48) solved for `ddq = pair(ddq1, ddq2)` at time t, with the joint pairs as complex
    numbers `q = q1 + i q2`, `dq = dq1 + i dq2`: Python complex numbers with `math.cos, math.sin`
    (one arm), or complex arrays of one shape with numpy's (a batch); the same operations either way.
    The leading arguments are what a trial holds fixed (bound once, `functools.partial`), the last
    three what `etilc_sim.integrate.rk4` passes; `terms(t)` is `payload_terms_48` at t (floats for one
    arm; for a batch the same numbers as 0-d arrays, which numpy takes without a conversion per call).

        M(q2, t) = [[m11a + m11b c2, m22 + m12b c2], [m22 + m12b c2, m22]]
        b = tau - C dq - F dq - G
          = [tau1 + h dq2 (2 dq1 + dq2) - f1 dq1 - f2 dq2 - G1 c1 - G2 c12,
             tau2 - h dq1^2 - f2 dq1 - f3 dq2 - G2 c12],  h = m12b s2,  f_i = v_i dm_p + dI_p
        M ddq = b by Cramer's rule.
    """
    m22, m12b, m11a, m11b, f1a, f1b, f2a, f2b, f3, g1, g2, gravity = terms(t)
    q2, dq1, dq2 = q.imag, dq.real, dq.imag
    c2 = cos(q2)
    m12 = m22 + m12b * c2
    m11 = m11a + m11b * c2
    hs = m12b * sin(q2)
    hv2 = hs * dq2
    f2 = f2a + f2b * c2
    b1 = tau1 + (dq1 * ((hv2 + hv2) - (f1a + f1b * c2)) + dq2 * (hv2 - f2))
    b2 = tau2 - (dq1 * (hs * dq1 + f2) + f3 * dq2)
    if gravity:
        q1 = q.real
        g12 = g2 * cos(q1 + q2)
        b1 = b1 - (g1 * cos(q1) + g12)
        b2 = b2 - g12
    det = m11 * m22 - m12 * m12
    return pair((m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det)


class PayloadTerms(dict):  # type: ignore[type-arg]
    """`payload_terms_48(k, t)` per t, kept once computed (the RK4 stage times recur every
    iteration), each value made by `kind` (`float`, or `np.array` for a batch's 0-d arrays); at
    most `LIMIT` times are kept (then it starts again), so an arm that runs on does not grow it."""

    LIMIT = 1 << 16

    def __init__(self, k: tuple[float, ...], kind: Callable[[float], Any]) -> None:
        super().__init__()
        self.k, self.kind = k, kind

    def __missing__(self, t: float) -> tuple[Any, ...]:
        if len(self) >= self.LIMIT:
            self.clear()
        kind = self.kind
        terms = self[t] = tuple(v if type(v) is bool else kind(v) for v in payload_terms_48(self.k, t))
        return terms


@dataclass(frozen=True)
class TwoLinkArm:
    """The simulated arm: geometry, constant parameters `theta = [p1, p2, p3]`, payload law."""

    geometry: TwoLinkGeometry = field(default_factory=TwoLinkGeometry)
    p1: float = 3.4
    p2: float = 0.2
    p3: float = 0.15
    payload: PayloadProfile = field(default_factory=PayloadProfile)

    def __post_init__(self) -> None:
        if not (self.p1 > 0.0 and self.p3 > 0.0 and self.p2 >= 0.0):
            raise ModelError(f"p1, p3 must be > 0 and p2 >= 0, got {self.p1}, {self.p2}, {self.p3}")

    @property
    def n_joints(self) -> int:
        return 2

    @property
    def n_theta(self) -> int:
        return 3

    @property
    def n_eta(self) -> int:
        return 4

    @property
    def theta(self) -> Vector:
        return np.array([self.p1, self.p2, self.p3])

    def eta(self, t: float) -> Vector:
        return self.payload.eta(t)

    def regressors(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> tuple[Matrix, Matrix]:
        return self.geometry.regressors(q, dq, db, ddb)

    def stacked_regressor(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        return self.geometry.stacked_regressor(q, dq, db, ddb)

    # -- eq. (48), written out term by term (independent of the regressors) ---------------
    def _payload(self, t: float) -> tuple[float, float, float, float]:
        m_p, i_p, dm_p, di_p = self.payload.eta(t)
        return float(m_p), float(i_p), float(dm_p), float(di_p)

    def _v(self, q2: float) -> tuple[float, float, float]:
        l1, l2 = self.geometry.l1_m, self.geometry.l2_m
        c2 = math.cos(q2)
        return l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2, l2 * l2 + l1 * l2 * c2, l2 * l2

    def mass_matrix(self, q: Vector, t: float) -> Matrix:
        m_p, i_p, _, _ = self._payload(t)
        c2 = math.cos(q[1])
        v1, v2, v3 = self._v(q[1])
        m11 = self.p1 + 2.0 * self.p2 * c2 + v1 * m_p + i_p
        m12 = self.p3 + self.p2 * c2 + v2 * m_p + i_p
        m22 = self.p3 + v3 * m_p + i_p
        return np.array([[m11, m12], [m12, m22]])

    def mass_matrix_rate(self, q: Vector, dq: Vector, t: float) -> Matrix:
        m_p = self.payload.mass(t)
        h = self.p2 + self.geometry.l1_m * self.geometry.l2_m * m_p
        dm_q = -h * math.sin(q[1]) * dq[1] * np.array([[2.0, 1.0], [1.0, 0.0]])
        # dM/dm_p * dm_p + dM/dI_p * dI_p is exactly F of eq. (48).
        return dm_q + self.payload_rate_matrix(q, t)

    def coriolis_matrix(self, q: Vector, dq: Vector, t: float) -> Matrix:
        m_p, _, _, _ = self._payload(t)
        h = (self.p2 + self.geometry.l1_m * self.geometry.l2_m * m_p) * math.sin(q[1])
        return np.array([[-dq[1] * h, -(dq[0] + dq[1]) * h], [dq[0] * h, 0.0]])

    def payload_rate_matrix(self, q: Vector, t: float) -> Matrix:
        _, _, dm_p, di_p = self._payload(t)
        v1, v2, v3 = self._v(q[1])
        return np.array([[v1, v2], [v2, v3]]) * dm_p + di_p

    def gravity(self, q: Vector, t: float) -> Vector:
        g = self.geometry.gravity_mps2
        if g == 0.0:
            return np.zeros(2)
        l1, l2 = self.geometry.l1_m, self.geometry.l2_m
        m_p = self.payload.mass(t)
        c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
        return np.array(
            [
                g / l1 * ((self.p1 - self.p3) * c1 + self.p2 * c12) + m_p * g * (l1 * c1 + l2 * c12),
                g / l1 * self.p2 * c12 + m_p * g * l2 * c12,
            ]
        )

    def lumped_theta(self, t: float) -> Vector:
        """theta_r of eq. (55) at time t (exact for the regressor when the payload is constant)."""
        l1, l2 = self.geometry.l1_m, self.geometry.l2_m
        m_p, i_p, _, _ = self._payload(t)
        return np.array([self.p1 - self.p3 + l1 * l1 * m_p, self.p3 + l2 * l2 * m_p + i_p, self.p2 + l1 * l2 * m_p])

    def acceleration(self, t: float, q: Vector, dq: Vector, tau: Vector) -> Vector:
        """Forward dynamics of eq. (48) for `q, dq, tau` of shape `(..., 2)` (a leading batch axis or none)."""
        q, dq, tau = (np.asarray(v, dtype=float) for v in (q, dq, tau))
        if q.ndim == 1:
            return np.array(self.acceleration2(t, *q.tolist(), *dq.tolist(), *tau.tolist()))
        ddq = forward_dynamics_48(self.batch_payload_terms, np.cos, np.sin, _complex_array, tau[..., 0], tau[..., 1], t,
                                  _complex_array(q[..., 0], q[..., 1]), _complex_array(dq[..., 0], dq[..., 1]))
        return np.stack((ddq.real, ddq.imag), axis=-1)

    def acceleration2(self, t: float, q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float
                      ) -> tuple[float, float]:
        """Forward dynamics of eq. (48) on Python floats, `(ddq1, ddq2)`: `forward_dynamics_48`."""
        ddq = forward_dynamics_48(self.payload_terms, math.cos, math.sin, complex, float(tau1), float(tau2), t,
                                  complex(q1, q2), complex(dq1, dq2))
        return ddq.real, ddq.imag

    def held_step(self, config: IntegratorConfig, t: float, x: Vector, tau: Vector) -> Vector:
        """Advance `x = [q1, q2, dq1, dq2]` (shape `(..., 4)`) over one sample with `tau` (`(..., 2)`)
        held: `etilc_sim.integrate.rk4` of `forward_dynamics_48` on the joint pairs as complex numbers
        `q1 + i q2`, `dq1 + i dq2` (Python complex numbers for one arm, the integrator's hot path;
        complex arrays for a batch, scaled by `array_weights(h, complex)`)."""
        h, substeps = config.dt_s / config.substeps, config.substeps
        if type(x) is not np.ndarray or x.ndim == 1:
            q1, q2, v1, v2 = x.tolist() if type(x) is np.ndarray else (float(v) for v in x)
            u1, u2 = tau.tolist() if type(tau) is np.ndarray else (float(v) for v in tau)
            acceleration = partial(forward_dynamics_48, self.payload_terms, math.cos, math.sin, complex, u1, u2)
            q, dq = rk4(acceleration, t, h, substeps, complex(q1, q2), complex(v1, v2))
            return np.array((q.real, q.imag, dq.real, dq.imag))
        x = np.asarray(x, dtype=float)
        tau = np.asarray(tau, dtype=float)
        accelerations = partial(forward_dynamics_48, self.batch_payload_terms, np.cos, np.sin, _complex_array,
                                tau[..., 0], tau[..., 1])
        q, dq = rk4(accelerations, t, h, substeps, _complex_array(x[..., 0], x[..., 1]),
                    _complex_array(x[..., 2], x[..., 3]), array_weights(h, complex))
        out = np.empty(x.shape)
        out[..., 0], out[..., 1], out[..., 2], out[..., 3] = q.real, q.imag, dq.real, dq.imag
        return out

    @cached_property
    def payload_terms(self) -> Callable[[float], tuple[Any, ...]]:
        """t -> `payload_terms_48` of this arm at t (floats), what one arm's `forward_dynamics_48` takes."""
        return PayloadTerms(self.dynamics_constants, float).__getitem__

    @cached_property
    def batch_payload_terms(self) -> Callable[[float], tuple[Any, ...]]:
        """`payload_terms` as 0-d arrays (the same numbers), what a batch's `forward_dynamics_48` takes:
        numpy takes a 0-d array operand without the conversion a float costs in every call."""
        return PayloadTerms(self.dynamics_constants, np.array).__getitem__

    @cached_property
    def dynamics_constants(self) -> tuple[float, ...]:
        """What `forward_dynamics_48` takes of the arm, once per arm: the payload's `m_0, k_1`; the mass
        matrix's `m11 = (m11a0 + m11am m) + (m11b0 + m11bm m) c2`, `m22 = m22a0 + m22am m`, `m12 = m22 +
        (m12b0 + m12bm m) c2`; F's `f1 = f1a + f1b c2`, `f2 = f2a + f2b c2`, `f3`; gravity's `G1 = g1a + g1m m`
        (of cos q1) and `G2 = g2a + g2m m` (of cos(q1 + q2))."""
        geo, pay = self.geometry, self.payload
        l1, l2, g = geo.l1_m, geo.l2_m, geo.gravity_mps2
        p1, p2, p3 = self.p1, self.p2, self.p3
        half_r2 = 0.5 * pay.radius_m * pay.radius_m  # I_p = m_p R^2 / 2
        dm_p = pay.rate_kgps
        di_p = dm_p * half_r2
        ll, two_l1l2, l2l2, l1l2 = l1 * l1 + l2 * l2, 2.0 * l1 * l2, l2 * l2, l1 * l2  # v1 = ll + two_l1l2 c2, ...
        f3 = l2l2 * dm_p + di_p
        return (pay.mass0_kg, dm_p, p1, ll + half_r2, 2.0 * p2, two_l1l2, p3, l2l2 + half_r2, p2, l1l2,
                ll * dm_p + di_p, two_l1l2 * dm_p, f3, l1l2 * dm_p, f3, g / l1 * (p1 - p3), g * l1, g / l1 * p2, g * l2)
