"""Fixed-step simulation with the torque held between samples (zero-order hold).

One control period `dt` is split into `substeps` classical RK4 steps; the torque and the
disturbance are constant over the whole period, as a torque-controlled arm holds the last
effort command between two samples.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable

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


def rk4_weights(h: float) -> tuple[float, float, float]:
    """What `rk4` scales the state by: `h / 2`, `h` and `h / 6`."""
    return 0.5 * h, h, h / 6.0


def rk4(acceleration: Callable[[float, Any, Any], Any], t: float, h: float, substeps: int, q: Any, dq: Any,
        weights: tuple[Any, Any, Any] | None = None) -> tuple[Any, Any]:
    """Classical RK4 for `ddq = acceleration(t, q, dq)`, `substeps` steps of `h` from `t`.

    `q` and `dq` are anything that adds and scales by a float: one arm's arrays `(n,)`, a batch's
    `(B, n)`, or the two-link arm's joint pair as one complex number `q1 + i q2` (a float or a
    complex array over a batch: adding and scaling by a real act on both parts alone, exactly).
    The stages: `k = (dq, ddq)` at `t`, `t + h/2` (twice) and `t + h`. `weights` are `rk4_weights(h)`
    in the form the state scales by most cheaply (0-d arrays of its dtype for a batch); the same
    numbers. Doubling is written as a sum (the same number, without a scaling).
    """
    mid = 0.5 * h  # the stage times' offset (a float: the payload's terms are kept per time)
    half, whole, sixth = rk4_weights(h) if weights is None else weights
    for i in range(substeps):
        ti = t + i * h
        a = acceleration(ti, q, dq)
        b = dq + half * a
        c = acceleration(ti + mid, q + half * dq, b)
        d = dq + half * c
        e = acceleration(ti + mid, q + half * b, d)
        f = dq + whole * e
        g = acceleration(ti + h, q + whole * d, f)
        q = q + sixth * (dq + (b + b) + (d + d) + f)
        dq = dq + sixth * (a + (c + c) + (e + e) + g)
    return q, dq


def held_step_arrays(model: RobotModel, config: IntegratorConfig, t: float, x: Vector, tau: Vector) -> Vector:
    """`rk4` over one sample for `x = [q, dq]` of shape `(..., 2 n)` with `tau` (`(..., n)`) held,
    through `model.acceleration` (which takes the same leading axes); the weights as 0-d arrays
    (`array_weights`: the same numbers, without numpy converting a float in every call)."""
    n = model.n_joints
    x = np.asarray(x, dtype=float)
    tau = np.asarray(tau, dtype=float)
    h = config.dt_s / config.substeps
    q, dq = rk4(lambda ti, qi, dqi: model.acceleration(ti, qi, dqi, tau), t, h, config.substeps, x[..., :n],
                x[..., n:], array_weights(h))
    return np.concatenate((q, dq), axis=-1)


@functools.lru_cache(maxsize=8)
def array_weights(h: float, dtype: type = float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`rk4_weights(h)` as 0-d arrays of `dtype` (read-only: float, or complex for a state of
    complex numbers), made once per step h and dtype."""
    weights = tuple(np.array(w, dtype=dtype) for w in rk4_weights(h))
    for w in weights:
        w.flags.writeable = False
    return weights  # type: ignore[return-value]


def step_zoh(model: RobotModel, config: IntegratorConfig, t: float, x: Vector, tau: Vector) -> Vector:
    """Advance the state `x = [q, dq]` from `t` to `t + dt` with `tau` held; returns the new state.

    The model's own `held_step` (`rk4` on its state's components): `x` of shape `(2 n,)` for one
    arm, `(B, 2 n)` for a batch of B arms of the same model.
    """
    return model.held_step(config, t, x, tau)
