"""Fixed-step simulation with the torque held between samples (zero-order hold).

One control period `dt` is split into `substeps` classical RK4 steps; the torque and the
disturbance are constant over the whole period, as a torque-controlled arm holds the last
effort command between two samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from etilc_sim.errors import ModelError
from etilc_sim.model import RobotModel, Vector


@dataclass(frozen=True)
class IntegratorConfig:
    """Sample period `dt_s` (s) and RK4 sub-steps per period."""

    dt_s: float = 1e-3
    substeps: int = 1

    def __post_init__(self) -> None:
        if not self.dt_s > 0.0:
            raise ModelError(f"dt_s must be > 0, got {self.dt_s}")
        if self.substeps < 1:
            raise ModelError(f"substeps must be >= 1, got {self.substeps}")


def _derivative(model: RobotModel, t: float, x: Vector, tau: Vector, out: Vector) -> None:
    n = model.n_joints
    out[:n] = x[n:]
    out[n:] = model.acceleration(t, x[:n], x[n:], tau)


def step_zoh(model: RobotModel, config: IntegratorConfig, t: float, x: Vector, tau: Vector) -> Vector:
    """Advance the state `x = [q, dq]` from `t` to `t + dt` with `tau` held; returns the new state.

    A 2-DOF model with the scalar `acceleration2(t, q1, q2, dq1, dq2, tau1, tau2)` (the two-link
    arm) is integrated on Python floats; any other model on arrays. Both paths apply the same
    RK4 operations in the same order, so they give the same numbers.
    """
    h = config.dt_s / config.substeps
    scalar = getattr(model, "acceleration2", None)
    if scalar is not None and model.n_joints == 2:
        return _step_zoh_2dof(scalar, config.substeps, h, t, x, tau)
    x = np.array(x, dtype=float)
    tau = np.asarray(tau, dtype=float)
    k1 = np.empty_like(x)
    k2 = np.empty_like(x)
    k3 = np.empty_like(x)
    k4 = np.empty_like(x)
    for i in range(config.substeps):
        ti = t + i * h
        _derivative(model, ti, x, tau, k1)
        _derivative(model, ti + 0.5 * h, x + (0.5 * h) * k1, tau, k2)
        _derivative(model, ti + 0.5 * h, x + (0.5 * h) * k2, tau, k3)
        _derivative(model, ti + h, x + h * k3, tau, k4)
        x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _step_zoh_2dof(
    acceleration2: Callable[..., tuple[float, float]], substeps: int, h: float, t: float, x: Vector, tau: Vector
) -> Vector:
    """The RK4 steps of `step_zoh` for `x = [q1, q2, dq1, dq2]`, written out on floats."""
    q1, q2, v1, v2 = float(x[0]), float(x[1]), float(x[2]), float(x[3])
    u1, u2 = float(tau[0]), float(tau[1])
    half, sixth = 0.5 * h, h / 6.0
    for i in range(substeps):
        ti = t + i * h
        # k = (dq, ddq) at the four RK4 stages
        a1, a2 = acceleration2(ti, q1, q2, v1, v2, u1, u2)
        b1, b2 = v1 + half * a1, v2 + half * a2
        c1, c2 = acceleration2(ti + half, q1 + half * v1, q2 + half * v2, b1, b2, u1, u2)
        d1, d2 = v1 + half * c1, v2 + half * c2
        e1, e2 = acceleration2(ti + half, q1 + half * b1, q2 + half * b2, d1, d2, u1, u2)
        f1, f2 = v1 + h * e1, v2 + h * e2
        g1, g2 = acceleration2(ti + h, q1 + h * d1, q2 + h * d2, f1, f2, u1, u2)
        q1 += sixth * (v1 + 2.0 * b1 + 2.0 * d1 + f1)
        q2 += sixth * (v2 + 2.0 * b2 + 2.0 * d2 + f2)
        v1 += sixth * (a1 + 2.0 * c1 + 2.0 * e1 + g1)
        v2 += sixth * (a2 + 2.0 * c2 + 2.0 * e2 + g2)
    return np.array([q1, q2, v1, v2])
