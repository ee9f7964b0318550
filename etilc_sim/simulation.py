"""The simulated arm as a stateful object: one instance per simulator (offline or node).

`ArmSimulation` holds the constant model and its own workspace (state, time, disturbance
phases); `reset` puts it at an initial state, `step` advances one held sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_sim.integrate import IntegratorConfig
from etilc_sim.model import RobotModel, Vector


@dataclass(frozen=True)
class InitialStateDistribution:
    """q_k(0) = q_base + q_spread r, dq_k(0) = dq_base + dq_spread r, r ~ U(0, 1) (section VI)."""

    q_base_rad: tuple[float, ...] = (1.0, 0.8)
    q_spread_rad: tuple[float, ...] = (0.1, 0.1)
    dq_base_radps: tuple[float, ...] = (0.0, 0.0)
    dq_spread_radps: tuple[float, ...] = (0.05, 0.05)

    def draw(self, seed: int, k: int) -> tuple[Vector, Vector]:
        """The initial state of iteration k: a function of `(seed, k)` alone, so a reset is
        reproducible whatever came before it."""
        n = len(self.q_base_rad)
        r = np.random.default_rng([seed, k]).uniform(0.0, 1.0, size=2 * n)
        q0 = np.asarray(self.q_base_rad) + np.asarray(self.q_spread_rad) * r[:n]
        dq0 = np.asarray(self.dq_base_radps) + np.asarray(self.dq_spread_radps) * r[n:]
        return q0, dq0


@dataclass(frozen=True)
class SinusoidalDisturbance:
    """d_k,i(t) = a_i sin(2 pi f t + phase_k,i), phases drawn per iteration; |d_k,i| <= a_i (eq. 56)."""

    amplitude_nm: tuple[float, ...] = (0.0, 0.0)
    frequency_hz: float = 0.5

    @property
    def active(self) -> bool:
        return any(a != 0.0 for a in self.amplitude_nm)

    def phases(self, seed: int, k: int) -> Vector:
        return np.random.default_rng([seed, k, 1]).uniform(0.0, 2.0 * np.pi, size=len(self.amplitude_nm))

    def value(self, t: float, phases: Vector) -> Vector:
        return np.asarray(self.amplitude_nm) * np.sin(2.0 * np.pi * self.frequency_hz * t + phases)


class ArmSimulation:
    """State `x = [q, dq]` at trial time `t`, advanced with the torque held over each sample.

    One arm (`x` of shape `(2 n,)`) or a batch of B arms of the same model, each with its own
    state and disturbance phases (`x` of shape `(B, 2 n)`, `reset` with `(B, n)` arrays).
    `reset` and `step` replace `x` by a new array (a model's `held_step` returns one) and never
    write into it: a view of `x` keeps the state it was taken of."""

    def __init__(
        self, model: RobotModel, integrator: IntegratorConfig, disturbance: SinusoidalDisturbance | None = None
    ) -> None:
        self.model = model
        self.integrator = integrator
        self.disturbance = disturbance or SinusoidalDisturbance(amplitude_nm=(0.0,) * model.n_joints)
        n = model.n_joints
        self.x = np.zeros(2 * n)
        self.tick = 0
        self._phases = np.zeros(n)
        self._disturbed = self.disturbance.active  # constant: the disturbance is frozen
        self._held_step = model.held_step

    @property
    def t(self) -> float:
        return self.tick * self.integrator.dt_s

    @property
    def q(self) -> Vector:
        return self.x[..., : self.model.n_joints]

    @property
    def dq(self) -> Vector:
        return self.x[..., self.model.n_joints :]

    def reset(self, q0: Vector, dq0: Vector, phases: Vector | None = None) -> None:
        """Start a trial at `t = 0` from `(q0, dq0)`; `phases` of the disturbance d_k."""
        self.x = np.concatenate([np.asarray(q0, dtype=float), np.asarray(dq0, dtype=float)], axis=-1)
        self.tick = 0
        if phases is not None:
            self._phases = np.asarray(phases, dtype=float)

    def step(self, tau: Vector) -> None:
        """Hold `tau` (N m) over one sample and advance the state."""
        t = self.tick * self.integrator.dt_s
        applied = tau
        if self._disturbed:
            applied = np.asarray(tau, dtype=float) + self.disturbance.value(t, self._phases)
        self.x = self._held_step(self.integrator, t, self.x, applied)  # step_zoh's call, bound once
        self.tick += 1
