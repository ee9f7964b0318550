"""Quintic blends: the desired error trajectory, eqs. (4)-(6), and the rectified reference (53).

Both are per-joint polynomials `x(t) = a0 + a1 t + a3 t^3 + a4 t^4 + a5 t^5` (a2 = 0) that start
at a measured value and rate and meet a target value, rate and acceleration at `t_eps`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.errors import LawError
from etilc_sim.model import Vector


@dataclass(frozen=True)
class QuinticBlend:
    """Coefficients `a[i] = [a0, a1, a2, a3, a4, a5]` per joint, valid on `[0, t_eps)`."""

    coefficients: np.ndarray  # shape (n_joints, 6)
    t_eps_s: float

    def __post_init__(self) -> None:
        # Contiguous columns and the derivative coefficients, once (frozen: past __setattr__);
        # the coefficients are made read-only so that they cannot drift from these.
        a = np.array(self.coefficients, dtype=float)
        a.flags.writeable = False
        object.__setattr__(self, "coefficients", a)
        a0, a1, a2, a3, a4, a5 = (np.ascontiguousarray(a[:, i]) for i in range(6))
        object.__setattr__(self, "_x", (a0, a1, a2, a3, a4, a5))
        object.__setattr__(self, "_dx", (a1, 2.0 * a2, 3.0 * a3, 4.0 * a4, 5.0 * a5))
        object.__setattr__(self, "_ddx", (2.0 * a2, 6.0 * a3, 12.0 * a4, 20.0 * a5))

    def evaluate(self, t: float) -> tuple[Vector, Vector, Vector]:
        """Value, first and second derivative at t (the polynomial, for any t):

        x = a0 + a1 t + a2 t^2 + a3 t^3 + a4 t^4 + a5 t^5, dx = a1 + 2 a2 t + ..., ddx = 2 a2 + 6 a3 t + ...
        """
        t2 = t * t
        t3 = t2 * t
        t4 = t3 * t
        t5 = t4 * t
        a0, a1, a2, a3, a4, a5 = self._x
        x = a0 + a1 * t + a2 * t2 + a3 * t3 + a4 * t4 + a5 * t5
        b1, b2, b3, b4, b5 = self._dx
        dx = b1 + b2 * t + b3 * t2 + b4 * t3 + b5 * t4
        c2, c3, c4, c5 = self._ddx
        ddx = c2 + c3 * t + c4 * t2 + c5 * t3
        return x, dx, ddx

    def sample(self, times: Vector) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`evaluate` on a grid: arrays of shape `(len(times), n_joints)`, the same numbers."""
        return self.evaluate(np.asarray(times, dtype=float)[:, None])  # type: ignore[arg-type]

    def on_basis(self, basis: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`sample` on the grid of `quintic_basis(times)`: three `(len(times), 6) @ (6, n_joints)`
        products (the same numbers to rounding; a grid's basis is computed once, the products cost
        microseconds, so a whole blend fits in one sample's time)."""
        a = self.coefficients.T
        return basis[0] @ a, basis[1] @ a, basis[2] @ a


def quintic_basis(times: Vector) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows `[1, t, t^2, t^3, t^4, t^5]` of a grid and their first and second derivatives,
    `(len(times), 6)` each: `x(t) = basis[0] @ a` for the coefficients `a` of a `QuinticBlend`."""
    t = np.asarray(times, dtype=float)[:, None]
    powers = t ** np.arange(6)  # t^0 .. t^5
    zero = np.zeros_like(t)
    i = np.arange(6)
    x = powers
    dx = np.hstack((zero, i[1:] * powers[:, :5]))  # i t^(i-1)
    ddx = np.hstack((zero, zero, (i[2:] * (i[2:] - 1)) * powers[:, :4]))  # i (i-1) t^(i-2)
    return x, dx, ddx


def quintic_blend(
    x0: Vector, v0: Vector, t_eps_s: float, x_end: Vector, v_end: Vector, a_end: Vector
) -> QuinticBlend:
    """The a2 = 0 quintic from `(x0, v0)` at 0 to `(x_end, v_end, a_end)` at `t_eps_s`.

    Closed form of the 3x3 inverse in eq. (6), the same as the coefficients A_{i,3..5} of (53)
    with `Q1 = x_end - v0 t_eps - x0`, `Q2 = v_end - v0`, `Q3 = a_end`.
    """
    if not t_eps_s > 0.0:
        raise LawError(f"t_eps_s must be > 0, got {t_eps_s}")
    x0 = np.asarray(x0, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    q1 = np.asarray(x_end, dtype=float) - v0 * t_eps_s - x0
    q2 = np.asarray(v_end, dtype=float) - v0
    q3 = np.asarray(a_end, dtype=float)
    te = t_eps_s
    a3 = 10.0 / te**3 * q1 - 4.0 / te**2 * q2 + 1.0 / (2.0 * te) * q3
    a4 = -15.0 / te**4 * q1 + 7.0 / te**3 * q2 - 1.0 / te**2 * q3
    a5 = 6.0 / te**5 * q1 - 3.0 / te**4 * q2 + 1.0 / (2.0 * te**3) * q3
    coefficients = np.stack([x0, v0, np.zeros_like(x0), a3, a4, a5], axis=1)
    return QuinticBlend(coefficients=coefficients, t_eps_s=te)


@dataclass(frozen=True)
class DesiredErrorTrajectory:
    """Eqs. (4)-(6): from the initial error `(e(0), de(0))` of iteration k to zero at `t_eps`,
    identically zero on `[t_eps, T]`."""

    blend: QuinticBlend

    def __post_init__(self) -> None:
        zero = np.zeros(self.blend.coefficients.shape[0])
        zero.flags.writeable = False  # shared by every call on [t_eps, T]
        object.__setattr__(self, "_zero", zero)

    def evaluate(self, t: float) -> tuple[Vector, Vector, Vector]:
        """`(q~d, dq~d, ddq~d)` at time t (read-only zeros on `[t_eps, T]`)."""
        if t >= self.blend.t_eps_s:
            zero = self._zero
            return zero, zero, zero
        return self.blend.evaluate(t)

    def sample(self, times: Vector) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`evaluate` on a grid: arrays of shape `(len(times), n_joints)`, zero from t_eps on."""
        times = np.asarray(times, dtype=float)
        parts = self.blend.sample(times)
        after = times >= self.blend.t_eps_s
        for part in parts:
            part[after] = 0.0
        return parts


def desired_error_trajectory(e0: Vector, de0: Vector, t_eps_s: float) -> DesiredErrorTrajectory:
    """Build eqs. (5)-(6) with `a0 = e(0)`, `a1 = de(0)`, `a2 = 0` and zero end conditions."""
    zero = np.zeros_like(np.asarray(e0, dtype=float))
    return DesiredErrorTrajectory(quintic_blend(e0, de0, t_eps_s, zero, zero, zero))
