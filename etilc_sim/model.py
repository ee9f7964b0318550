"""The robot-model interface shared by the simulator and the controllers' regressors.

A model holds constants only (link geometry, constant parameters, payload law) and is never
modified by the algorithms that use it, as Pinocchio keeps `Model` apart from `Data`.

The dynamics are the paper's eq. (1)/(3):

    M(q, phi(t)) ddq + C(q, dq, phi(t)) dq + F(q, dphi(t)) dq + G(q, phi(t)) = tau

and Property 3 (eq. 2) is exposed as two regressors,

    M ddb + C db + F (db/2 + dq/2) + G = Phi(q, dq, db, ddb) theta + W(q, dq, db, ddb) eta(t),

with theta constant (n_theta) and eta(t) time-varying (n_eta).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


@runtime_checkable
class RegressorModel(Protocol):
    """What a controller may know of an arm: its sizes and the regressors of Property 3."""

    n_joints: int
    n_theta: int
    n_eta: int

    def regressors(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> tuple[Matrix, Matrix]:
        """Return `(Phi, W)` of eq. (2): shapes `(n, n_theta)` and `(n, n_eta)`."""
        ...

    def stacked_regressor(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        """`[Phi | W]` in one array, `(n, n_theta + n_eta)`; for inputs `(B, n)` (a batch of arms of
        this model) `(B, n, n_theta + n_eta)`."""
        ...


@runtime_checkable
class RobotModel(RegressorModel, Protocol):
    """An n-DOF arm with time-varying payload: eq. (1) and Properties 1-3."""

    theta: Vector

    def eta(self, t: float) -> Vector:
        """Time-varying parameters eta(t) (for the two-link arm `[m_p, I_p, dm_p, dI_p]`)."""
        ...

    def mass_matrix(self, q: Vector, t: float) -> Matrix:
        """M(q, phi(t)), symmetric positive definite (Property 1)."""
        ...

    def mass_matrix_rate(self, q: Vector, dq: Vector, t: float) -> Matrix:
        """dM/dt along the motion, including the payload's rate."""
        ...

    def coriolis_matrix(self, q: Vector, dq: Vector, t: float) -> Matrix:
        """C(q, dq, phi(t))."""
        ...

    def payload_rate_matrix(self, q: Vector, t: float) -> Matrix:
        """F(q, dphi(t)), the symmetric term due to the changing payload."""
        ...

    def gravity(self, q: Vector, t: float) -> Vector:
        """G(q, phi(t))."""
        ...

    def acceleration(self, t: float, q: Vector, dq: Vector, tau: Vector) -> Vector:
        """Forward dynamics: ddq solving eq. (1) for the applied torque `tau`; `q, dq, tau` of shape
        `(n,)`, or `(B, n)` for a batch of arms of this model."""
        ...

    def held_step(self, config: object, t: float, x: Vector, tau: Vector) -> Vector:
        """`x = [q, dq]` one sample on with `tau` held (`etilc_sim.integrate.rk4`); `(2 n,)` or `(B, 2 n)`,
        a new array (`x` is not written)."""
        ...


def inverse_dynamics(model: RobotModel, t: float, q: Vector, dq: Vector, ddq: Vector) -> Vector:
    """Left-hand side of eq. (1): the torque that produces `ddq` at `(t, q, dq)`."""
    return (
        model.mass_matrix(q, t) @ ddq
        + (model.coriolis_matrix(q, dq, t) + model.payload_rate_matrix(q, t)) @ dq
        + model.gravity(q, t)
    )
