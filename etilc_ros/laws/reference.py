"""The desired joint trajectory q_d(t) of section VI: q_d = [0.8 cos t, 0.5 cos(pi t / 2)].

For an arm whose joints cannot swing about zero (the Panda's joint 4 lives in [-3.07, -0.07] rad)
each joint may carry an offset: q_d,i = offset_i + amplitude_i cos(rate_i t).

Or a motion of the user's own (`reference.file`, read by `etilc_ros.motion`): `SplineReference`,
a C2 spline through its points. Both give q_d, dq_d and ddq_d (the laws need all three) and
`knots`: the points a motion was given by (None for the cosines).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

import numpy as np

from etilc_ros.laws.errors import LawError
from etilc_ros.params import table_default
from etilc_sim.model import Vector


@dataclass(frozen=True)
class CosineReference:
    """q_d,i(t) = offset_i + amplitude_i cos(rate_i t), with its derivatives; no offset: zeros."""

    amplitude_rad: tuple[float, ...] = table_default("reference.amplitude_rad")
    angular_rate_radps: tuple[float, ...] = table_default("reference.angular_rate_radps")
    offset_rad: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if len(self.amplitude_rad) != len(self.angular_rate_radps):
            raise LawError(
                "reference.amplitude_rad and reference.angular_rate_radps must have the same length, "
                f"got {len(self.amplitude_rad)} and {len(self.angular_rate_radps)}"
            )
        if self.offset_rad and len(self.offset_rad) != len(self.amplitude_rad):
            raise LawError(f"reference.offset_rad must have {len(self.amplitude_rad)} elements, got {len(self.offset_rad)}")
        # no offset (the paper's q_d): no addition at all, so its numbers stay bit for bit
        object.__setattr__(self, "_offset", np.asarray(self.offset_rad, dtype=float) if any(self.offset_rad) else None)
        # The per-sample arrays, built once (the dataclass is frozen: set them past __setattr__).
        a = np.asarray(self.amplitude_rad, dtype=float)
        w = np.asarray(self.angular_rate_radps, dtype=float)
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_w", w)
        object.__setattr__(self, "_neg_aw", -a * w)
        object.__setattr__(self, "_neg_aww", -a * w * w)

    @property
    def n_joints(self) -> int:
        return len(self.amplitude_rad)

    def evaluate(self, t: float) -> tuple[Vector, Vector, Vector]:
        """Return `(q_d, dq_d, ddq_d)` at time t."""
        wt = self._w * t
        c = np.cos(wt)
        if self._offset is not None:
            return self._offset + self._a * c, self._neg_aw * np.sin(wt), self._neg_aww * c
        return self._a * c, self._neg_aw * np.sin(wt), self._neg_aww * c

    def position(self, t: float) -> Vector:
        """q_d(t) alone (the first element of `evaluate`)."""
        if self._offset is not None:
            return self._offset + self._a * np.cos(self._w * t)
        return self._a * np.cos(self._w * t)

    def position_values(self, t: float) -> list[float]:
        """q_d(t) as floats (`math.cos`, no array): what the per-sample metrics compare with."""
        a, w = self.amplitude_rad, self.angular_rate_radps
        if self._offset is not None:
            return [o + ai * math.cos(wi * t) for o, ai, wi in zip(self.offset_rad, a, w)]
        return [ai * math.cos(wi * t) for ai, wi in zip(a, w)]

    def sample(self, times: Vector) -> tuple[Vector, Vector, Vector]:
        """Evaluate on a grid: arrays of shape `(len(times), n_joints)`."""
        a = np.asarray(self.amplitude_rad, dtype=float)[None, :]
        w = np.asarray(self.angular_rate_radps, dtype=float)[None, :]
        wt = w * np.asarray(times, dtype=float)[:, None]
        q = a * np.cos(wt) if self._offset is None else self._offset + a * np.cos(wt)
        return q, -a * w * np.sin(wt), -a * w * w * np.cos(wt)

    @property
    def knots(self) -> None:
        """A cosine has no points of its own (a file motion's are `SplineReference.knots`)."""
        return None

    def describe(self) -> str:
        """The motion in use, for the startup line."""
        return "cosine (reference.amplitude_rad, angular_rate_radps, offset_rad)"


class SplineReference:
    """q_d(t) through given points: a spline twice continuously differentiable, with its derivatives.

    `times_s` (K,), `positions_rad` (K, n); `velocities_radps` and `accelerations_radps2` (K, n)
    with NaN where a point gives none (a row all NaN, or the whole array None: none given).

    - No velocity anywhere: scipy's `CubicSpline` through the positions, at rest at both ends
      (`bc_type="clamped"`): C2, cubic between points.
    - Otherwise: scipy's `BPoly.from_derivatives`, quintic between points, with q, dq, ddq at each
      point: the given ones, and where a point gives none, the velocity of that clamped cubic spline
      and the acceleration of a not-a-knot cubic spline through the velocities. Position, velocity and
      acceleration are continuous at every point (each point's values are shared by both pieces),
      so the curve is C2 and passes through every given position, velocity and acceleration.

    Immutable; `source` names where the points came from (the startup line says it).
    """

    def __init__(
        self, times_s: np.ndarray, positions_rad: np.ndarray, velocities_radps: np.ndarray | None = None,
        accelerations_radps2: np.ndarray | None = None, *, source: str = "points",
    ) -> None:
        from scipy.interpolate import BPoly, CubicSpline, PPoly  # scipy only where a file motion is used

        t = np.array(times_s, dtype=float)
        q = np.array(positions_rad, dtype=float)
        if t.ndim != 1 or q.ndim != 2 or q.shape[0] != t.shape[0] or t.shape[0] < 2:
            raise LawError(f"a motion needs at least 2 points of (time, positions), got times {t.shape}, positions {q.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0.0)):
            raise LawError("the motion's times must be finite and strictly increasing")
        if not np.all(np.isfinite(q)):
            raise LawError("the motion's positions must be finite")
        nan = np.full_like(q, np.nan)
        dq = nan.copy() if velocities_radps is None else np.array(velocities_radps, dtype=float)
        ddq = nan.copy() if accelerations_radps2 is None else np.array(accelerations_radps2, dtype=float)
        if dq.shape != q.shape or ddq.shape != q.shape:
            raise LawError(f"velocities and accelerations must be {q.shape} like the positions, got {dq.shape}, {ddq.shape}")
        cubic = CubicSpline(t, q, axis=0, bc_type="clamped")
        if np.all(np.isnan(dq)) and np.all(np.isnan(ddq)):
            spline: PPoly = cubic
        else:
            dq = np.where(np.isnan(dq), cubic(t, 1), dq)
            ddq = np.where(np.isnan(ddq), CubicSpline(t, dq, axis=0)(t, 1), ddq)
            spline = PPoly.from_bernstein_basis(BPoly.from_derivatives(t, np.stack((q, dq, ddq), axis=1)))
        self.source = source
        self._t, self._q = t, q
        self._t.setflags(write=False)
        self._q.setflags(write=False)
        self._spline, self._d1, self._d2 = spline, spline.derivative(1), spline.derivative(2)
        self.n_joints = int(q.shape[1])

    @property
    def knots(self) -> tuple[np.ndarray, np.ndarray]:
        """The motion's points: times (K,) and positions (K, n), in the order of joint_names."""
        return self._t, self._q

    @property
    def duration_s(self) -> float:
        """The time of the last point."""
        return float(self._t[-1])

    def describe(self) -> str:
        """The motion in use, for the startup line: its file, points and length."""
        return f"{self.source} ({len(self._t)} points, {self.duration_s:g} s)"

    def evaluate(self, t: float) -> tuple[Vector, Vector, Vector]:
        """Return `(q_d, dq_d, ddq_d)` at time t."""
        return self._spline(t), self._d1(t), self._d2(t)

    def position(self, t: float) -> Vector:
        """q_d(t) alone (the first element of `evaluate`)."""
        return self._spline(t)

    def position_values(self, t: float) -> list[float]:
        """q_d(t) as floats: the same numbers as `position(t)`."""
        return self._spline(t).tolist()  # type: ignore[no-any-return]

    def sample(self, times: Vector) -> tuple[Vector, Vector, Vector]:
        """Evaluate on a grid: arrays of shape `(len(times), n_joints)`."""
        times = np.asarray(times, dtype=float)
        return self._spline(times), self._d1(times), self._d2(times)


Reference = Union[CosineReference, SplineReference]  # what the laws and metrics take as q_d
