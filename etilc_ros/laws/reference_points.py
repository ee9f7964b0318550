"""The motion in use as points: what the trial manager publishes on `/etilc/reference`, and q_d
back from those points (what `etilc report` draws from a bag).

`reference_points(reference, grid)`: the points of the motion with q_d, dq_d and ddq_d there.
A motion from a file (`reference.file`, a reference with `knots`) is published at its own points,
its knots; the cosine of section VI at every `REFERENCE_SAMPLE_S` of the trial grid and at T.

`ReferencePoints.sample(times)`: q_d, dq_d, ddq_d anywhere in [0, T] from the points alone, by the
piecewise quintic that matches q_d, dq_d and ddq_d at every point (scipy's
`BPoly.from_derivatives`). A reference that is a polynomial of degree 5 or less between two of
its points (a cubic or quintic spline through the knots) is reproduced exactly (to rounding); the
cosine, between samples 10 ms apart, to ~1e-15 rad (the quintic's error: h^6 max|q^(6)| / 46080).

No ROS here: `etilc_msgs_py.convert` puts the points into a `trajectory_msgs/msg/JointTrajectory`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.errors import LawError

#: Spacing of the published samples of a reference without knots (s): 100 Hz draws q_d well and
#: keeps the message small (5 s of the paper's motion: 501 points).
REFERENCE_SAMPLE_S = 0.01


@dataclass(frozen=True)
class ReferencePoints:
    """Times `t` (K,) strictly increasing, and q_d, dq_d, ddq_d there (K, n); `knots`: the points
    are the motion's own (a file's), not samples of it. `dq` or `ddq` may be None (a trajectory
    without them): q_d is then matched to the order given."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    ddq: np.ndarray | None
    knots: bool = False

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
            raise LawError(f"reference points: {t.size} times, need at least 2, finite and strictly increasing")
        for name in ("q", "dq", "ddq"):
            values = getattr(self, name)
            if values is not None and np.shape(values) != (t.size, np.shape(self.q)[1]):
                raise LawError(f"reference points: {name} has shape {np.shape(values)}, expected ({t.size}, n)")

    @property
    def n_joints(self) -> int:
        return int(np.shape(self.q)[1])

    def _polynomial(self) -> object:
        from scipy.interpolate import BPoly

        orders = [self.q] + [d for d in (self.dq, self.ddq) if d is not None]
        if self.ddq is not None and self.dq is None:
            orders = [self.q]  # an acceleration without a velocity: positions alone
        y = np.stack(orders, axis=1)  # (K, derivatives, n)
        return BPoly.from_derivatives(np.asarray(self.t, dtype=float), y)

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d, dq_d, ddq_d at `times` (inside [t_0, t_K-1]; outside: the nearest end held), (len(times), n)."""
        poly = self._polynomial()
        tt = np.clip(np.asarray(times, dtype=float), float(self.t[0]), float(self.t[-1]))
        return poly(tt), poly.derivative(1)(tt), poly.derivative(2)(tt)  # type: ignore[attr-defined]


def reference_points(reference: object, grid: object, step_s: float = REFERENCE_SAMPLE_S) -> ReferencePoints:
    """The points published for `reference` on the trial `grid` (a `TrialGrid`): its knots when it
    has them (`reference.knots` -> (t (K,), q (K, n)) or None), else every `step_s` of the grid
    (a whole number of samples, at least one) and T; q_d, dq_d, ddq_d from `reference.sample`."""
    knots = getattr(reference, "knots", None)
    if knots is not None:
        times = np.asarray(knots[0], dtype=float)
    else:
        dt, n_ticks = float(grid.dt_s), int(grid.n_ticks)  # type: ignore[attr-defined]
        stride = max(1, int(round(step_s / dt)))
        j = np.arange(0, n_ticks + 1, stride)
        if j[-1] != n_ticks:
            j = np.append(j, n_ticks)
        times = j * dt
    q, dq, ddq = reference.sample(times)  # type: ignore[attr-defined]
    return ReferencePoints(times, np.asarray(q, dtype=float), np.asarray(dq, dtype=float), np.asarray(ddq, dtype=float),
                           knots=knots is not None)
