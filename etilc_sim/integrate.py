"""Fixed-step simulation with the torque held between samples (zero-order hold).

One control period `dt` is split into `substeps` classical RK4 steps; the torque and the
disturbance are constant over the whole period, as a torque-controlled arm holds the last
effort command between two samples.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    fast = getattr(model, "acceleration_into", None)
    if fast is not None and n == 2:
        ddq = out[n:]
        fast(t, x[0], x[1], x[2], x[3], tau[0], tau[1], ddq)
    else:
        out[n:] = model.acceleration(t, x[:n], x[n:], tau)


def step_zoh(model: RobotModel, config: IntegratorConfig, t: float, x: Vector, tau: Vector) -> Vector:
    """Advance the state `x = [q, dq]` from `t` to `t + dt` with `tau` held; returns the new state."""
    h = config.dt_s / config.substeps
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
