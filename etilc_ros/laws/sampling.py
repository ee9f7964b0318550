"""Sampled-data evaluation of the same-sample feedback in the continuous laws (13), (15), (51).

In the paper's laws the torque contains `-(gamma1 I + gamma3 W W^T) s` (and the analogues in
(51), (57)): a feedback on `s` whose gain grows with `|W|^2`. Held over one sample `dt`
(zero-order hold), it moves `s` by about `-dt M^-1 K s`; once `dt K / m` passes 2 the sampled
loop is unstable, although the continuous one is not. The backward-Euler (implicit) treatment
evaluates the law at the error the held torque will leave at the end of the sample,

    s_bar = (I + (dt / m_lb) K)^-1 s,

with `m_lb` a lower bound of the smallest eigenvalue of M. Then `dt M^-1 K` acting on `s_bar`
never exceeds 1 in norm: the sampled loop contracts for any gain, and `s_bar -> s` as
`dt -> 0`, so the law tends to the paper's one. See docs/deviations.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from etilc_ros.laws.errors import LawError
from etilc_ros.params import table_default
from etilc_sim import lapack
from etilc_sim.model import Matrix, Vector

SamplingMode = Literal["implicit", "literal"]
_ZERO, _ONE = np.array(0.0), np.array(1.0)  # 0-d: numpy converts a float operand in every call


@dataclass(frozen=True)
class SamplingConfig:
    """`mode`: `implicit` (default) or `literal` (the paper's law taken at the sample as is)."""

    mode: SamplingMode = table_default("sampling.mode")
    inertia_bound_kgm2: float = table_default("sampling.inertia_bound_kgm2")

    def __post_init__(self) -> None:
        if self.mode not in ("implicit", "literal"):
            raise LawError(f"sampling.mode must be 'implicit' or 'literal', got {self.mode!r}")
        if not self.inertia_bound_kgm2 > 0.0:
            raise LawError(f"sampling.inertia_bound_kgm2 must be > 0, got {self.inertia_bound_kgm2}")

    def sampled_error(self, s: Vector, gain: Matrix, dt: float) -> Vector:
        """`s_bar` for the feedback gain matrix `gain` (symmetric, positive semi-definite)."""
        if self.mode == "literal":
            return s
        return implicit_error(dt / self.inertia_bound_kgm2, gain, 1.0, 0.0, np.asarray(s, dtype=float))

    def sampled_error_ww(self, s: Vector, ww: Matrix, gamma1: float, gamma3: float, dt: float) -> Vector:
        """`sampled_error(s, gamma1 I + gamma3 ww, dt)` (ww = W W^T of (13)): `implicit_error`."""
        if self.mode == "literal":
            return s
        return implicit_error(dt / self.inertia_bound_kgm2, ww, gamma3, gamma1, s)


def implicit_error2(a00, a01, a10, a11, s0, s1):  # type: ignore[no-untyped-def]
    """`s_bar = A^-1 s` for two joints by Cramer's rule (`A = I + c K` of `implicit_error`), on floats
    or on arrays over a batch."""
    det = a00 * a11 - a01 * a10
    return (a11 * s0 - a01 * s1) / det, (a00 * s1 - a10 * s0) / det


def implicit_error(c, ww, weight, diagonal, s):  # type: ignore[no-untyped-def]
    """`s_bar = (I + c K)^-1 s` with `K = weight ww + diag(diagonal)` (ww symmetric), for one arm
    (`s` of shape `(n,)`, `ww` `(n, n)`, the others floats or `(n,)`) or a batch (`s` `(B, n)`, `ww`
    `(B, n, n)`, `c` and `weight` floats or `(B, 1)`, `diagonal` a float, `(B, 1)` or `(B, n)`).

    Two joints by Cramer's rule (`implicit_error2`: on Python floats for one arm); more by
    LAPACK's Cholesky solve for one arm (A is symmetric positive definite) and `np.linalg.solve`
    for a batch."""
    n = s.shape[-1]
    if s.ndim == 1:
        if n == 2:
            (m00, m01), (m10, m11) = ww.tolist()
            if type(diagonal) is np.ndarray:
                d0, d1 = diagonal.tolist()
            else:
                d0 = d1 = diagonal
            s0, s1 = s.tolist()
            k00, k01, k10, k11 = d0 + weight * m00, 0.0 + weight * m01, 0.0 + weight * m10, d1 + weight * m11
            return np.array(implicit_error2(c * k00 + 1.0, c * k01, c * k10, c * k11 + 1.0, s0, s1))
        a = (c * weight) * ww
        a.flat[:: n + 1] += c * diagonal + 1.0  # I + c (weight ww + diag(diagonal))
        _, x, info = lapack.dposv()(a, s)
        return x if info == 0 else np.linalg.solve(a, s)
    if n == 2:  # per-trial values as (B,) rows, shared ones as 0-d arrays: the one arm's operations, entry by entry
        w = weight[:, 0] if _ndim(weight) == 2 else weight
        cc = c[:, 0] if _ndim(c) == 2 else c
        d0, d1 = (diagonal[:, 0], diagonal[:, -1]) if _ndim(diagonal) == 2 else (diagonal, diagonal)
        # ww is symmetric bit for bit (numpy's product of a matrix with its transpose), so a10 is a01
        k00, k01, k11 = d0 + w * ww[:, 0, 0], _ZERO + w * ww[:, 0, 1], d1 + w * ww[:, 1, 1]
        a01 = cc * k01
        out = np.empty(s.shape)
        out[:, 0], out[:, 1] = implicit_error2(cc * k00 + _ONE, a01, a01, cc * k11 + _ONE, s[:, 0], s[:, 1])
        return out
    cw = np.multiply(c, weight)  # a float, 0-d or (B, 1): against (B, n, n) as a scalar or (B, 1, 1)
    a = np.multiply(cw[:, :, None] if np.ndim(cw) == 2 else cw, ww)
    a.reshape(a.shape[0], n * n)[:, :: n + 1] += np.multiply(c, diagonal) + 1.0  # the diagonals (a view), as for one arm
    return np.linalg.solve(a, s[..., None])[..., 0]


def _ndim(value) -> int:  # type: ignore[no-untyped-def]
    """`np.ndim` without its call for an array (a float has none)."""
    return value.ndim if type(value) is np.ndarray else 0
