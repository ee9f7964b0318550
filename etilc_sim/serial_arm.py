"""Any serial arm as the paper's plant (eq. 1) and its regressors (Property 3, eq. 2).

`ChainRegressorModel` is what a controller may know: the chain's kinematics and gravity; it
gives `Phi` (the constant `theta`: 10 inertial parameters per link, then one armature per joint)
and `W` (the payload's parameters `eta(t) = [pi_p(t), dpi_p(t)/dt]`, 20 of them) with

    Phi theta + W eta = M ddb + C(q, dq) db + F (db/2 + dq/2) + G,

C the Christoffel-consistent Coriolis matrix (Property 2: `dM/dt - 2C - F` is skew, F = dM/dt
through the payload). `SerialChainArm` is the simulated arm: the same chain with its true
inertias, the drives' armature (reflected rotor inertia `I_a`, adding `diag(I_a)` to M; a URDF
has none), the payload `pi_p(t) = m_p(t) pi_unit` of a disc of radius R at the tip, gravity,
and effort limits. Derivation: docs/n_joint_dynamics.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from etilc_sim import chain_dynamics as dyn
from etilc_sim import lapack
from etilc_sim.chain import N_PARAMETERS, ChainData, ChainKinematics, SerialChain, frozen, parameters_from_com
from etilc_sim.chain_regressor import payload_rate_regressor, slotine_li_regressor
from etilc_sim.errors import ModelError
from etilc_sim.integrate import IntegratorConfig, held_step_arrays
from etilc_sim.model import Matrix, Vector, inverse_dynamics
from etilc_sim.payload import PayloadProfile
from etilc_sim.pinocchio_backend import NominalGravity, PinocchioForwardDynamics, PinocchioRegressor

STANDARD_GRAVITY = (0.0, 0.0, -9.81)  # m/s^2, along -z of the base (REP 103: z up)


def gravity_vector(gravity_mps2: float) -> Vector:
    """Gravity of magnitude `gravity_mps2` along -z of the base link."""
    if not gravity_mps2 >= 0.0:
        raise ModelError(f"gravity_mps2 must be >= 0, got {gravity_mps2}")
    return np.array([0.0, 0.0, -gravity_mps2])


@dataclass(frozen=True)
class ChainPayload:
    """The paper's vessel at the tip: mass `m_p(t)` of `profile`, a uniform disc of radius R
    (`profile.radius_m`) about the tip's z axis, centred at `com_m` in the tip frame:
    `I_c = m_p diag(R^2/4, R^2/4, R^2/2)`, so `I_zz = m_p R^2 / 2` as in section VI."""

    profile: PayloadProfile = field(default_factory=PayloadProfile)
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.com_m) != 3 or not all(np.isfinite(self.com_m)):
            raise ModelError(f"payload com_m must be 3 finite numbers, got {self.com_m}")

    @property
    def unit_parameters(self) -> Vector:
        """`pi` of the payload per kilogram, in the tip frame."""
        r2 = self.profile.radius_m ** 2
        return parameters_from_com(1.0, np.asarray(self.com_m, dtype=float), np.diag([r2 / 4.0, r2 / 4.0, r2 / 2.0]))

    def eta(self, t: float) -> Vector:
        """`eta(t) = [pi_p(t), dpi_p/dt]` (20 values)."""
        unit = self.unit_parameters
        return np.concatenate((self.profile.mass(t) * unit, self.profile.rate_kgps * unit))


BACKENDS = ("pinocchio", "numpy")  # pinocchio: its C++ (the default, per sample); numpy: chain_dynamics, chain_regressor


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ModelError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")


class ChainRegressorModel:
    """The regressors of Property 3 from the chain's kinematics and gravity alone.

    `backend`: `pinocchio` (two joint torque regressors and a Jacobian in C++, the default) or
    `numpy` (`chain_regressor`, the derivation as written); the same numbers to round-off.
    Holds its own workspace: one instance per user (one law, one thread).
    """

    def __init__(self, kinematics: ChainKinematics, gravity: Vector = STANDARD_GRAVITY, *, backend: str = "pinocchio") -> None:
        _check_backend(backend)
        self.backend = backend
        self.kinematics = kinematics
        self.gravity = frozen(gravity)
        if self.gravity.shape != (3,):
            raise ModelError(f"gravity must be a 3-vector (m/s^2), got {self.gravity.shape}")
        n = kinematics.n_joints
        self.n_joints = n
        self.n_links = N_PARAMETERS * n  # columns of the links' pi in Phi, then n armature columns
        self.n_theta = self.n_links + n
        self.n_eta = 2 * N_PARAMETERS
        self._data: ChainData = kinematics.create_data()
        self._pinocchio = PinocchioRegressor(kinematics, self.gravity) if backend == "pinocchio" else None
        width = self.n_theta + self.n_eta
        self._diagonal = np.arange(n) * (width + 1) + self.n_links  # flat indices of [Phi | W][j, n_links + j]

    def regressors(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> tuple[Matrix, Matrix]:
        """`(Phi, W)`, `(n, 11 n)` and `(n, 20)`, at `(q, dq, db = dq_z, ddb = ddq_z)`: the two
        blocks of `stacked_regressor`."""
        y = self.stacked_regressor(q, dq, db, ddb)
        return y[:, : self.n_theta], y[:, self.n_theta :]

    def stacked_regressor(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        """`[Phi | W]`, `(n, 11 n + 20)`, in one array: the links' Slotine-Li columns, the
        armature's `diag(ddb)`, the payload's columns, then its rate's. A batch `(B, n)` of inputs
        gives `(B, n, 11 n + 20)`: Pinocchio's algorithms arm by arm, the rest on the batch (the numpy
        backend arm by arm)."""
        if not all(type(v) is np.ndarray for v in (q, dq, db, ddb)):
            q, dq, db, ddb = (np.asarray(v, dtype=float) for v in (q, dq, db, ddb))
        if q.ndim > 1 and self._pinocchio is None:
            return np.stack([self.stacked_regressor(*row) for row in zip(q, dq, db, ddb)])
        n, links, n_theta = self.n_joints, self.n_links, self.n_theta
        if self._pinocchio is not None:
            # [links | armature | payload | rate]: Pinocchio's blocks written in place, the armature's diag(ddb)
            out = np.empty(q.shape[:-1] + (n, n_theta + self.n_eta))
            self._pinocchio.regressor_into(out[..., :links], out[..., n_theta : n_theta + N_PARAMETERS],
                                           out[..., n_theta + N_PARAMETERS :], q, dq, db, ddb)
            out[..., links:n_theta] = 0.0
            out.reshape(q.shape[:-1] + (-1,))[..., self._diagonal] = ddb  # armature: I_a,j ddb_j
            return out
        xi = 0.5 * (db + dq)
        y = slotine_li_regressor(self.kinematics, self._data, q, dq, db, ddb, self.gravity)
        out = np.zeros((n, n_theta + self.n_eta))
        out[:, :links] = y[:, :links]
        out.flat[self._diagonal] = ddb
        out[:, n_theta : n_theta + N_PARAMETERS] = y[:, links:]
        out[:, n_theta + N_PARAMETERS :] = payload_rate_regressor(self.kinematics, self._data, xi)
        return out


class SerialChainArm:
    """The simulated arm: a `SerialChain` with its payload, gravity and effort limits (eq. 1).

    The torque applied is the command clipped to each joint's URDF effort limit (an actuator
    cannot give more). `gravity_compensated`: the arm is a driver that adds its links' own gravity
    `G(q)` (`NominalGravity`: the URDF's, no payload) to the clipped command, as Franka's FCI does
    (`plant.gravity_compensated`). Holds its own `ChainData`: one instance per simulator.
    """

    def __init__(
        self, chain: SerialChain, payload: ChainPayload | None = None, gravity: Vector = STANDARD_GRAVITY,
        *, armature_kgm2: Vector | None = None, limit_effort: bool = True, backend: str = "pinocchio",
        gravity_compensated: bool = False,
    ) -> None:
        _check_backend(backend)
        lapack.dposv()  # the checked path's Cholesky solve: imported now, never inside a tick
        self.backend = backend
        self.chain = chain
        self.payload = payload or ChainPayload()
        self.geometry = ChainRegressorModel(chain.kinematics, gravity, backend=backend)
        self.gravity_vector_mps2 = self.geometry.gravity  # in the base frame
        self.n_joints = chain.n_joints
        self.n_theta = self.geometry.n_theta
        self.n_eta = self.geometry.n_eta
        self.armature_kgm2 = frozen(np.zeros(chain.n_joints) if armature_kgm2 is None else armature_kgm2)
        if self.armature_kgm2.shape != (chain.n_joints,) or not np.all(self.armature_kgm2 >= 0.0):
            raise ModelError(f"armature_kgm2 must be {chain.n_joints} values >= 0, got {armature_kgm2}")
        self.theta = frozen(np.concatenate((chain.link_parameters().ravel(), self.armature_kgm2)))
        self._links = chain.link_parameters()
        self._unit = self.payload.unit_parameters
        self.effort_limit_nm = frozen([lim.effort_nm for lim in chain.limits]) if limit_effort else None
        self._data = chain.create_data()
        self._lower_limit_nm = None if self.effort_limit_nm is None else frozen(-self.effort_limit_nm)
        self._aba = PinocchioForwardDynamics(
            chain.kinematics, self._links, self._unit, self.gravity_vector_mps2, self.armature_kgm2,
            self.payload.profile.mass, self.payload.profile.rate_kgps) if backend == "pinocchio" else None
        self.gravity_compensated = bool(gravity_compensated)
        self._driver_gravity = (NominalGravity(chain.kinematics, self._links, self.gravity_vector_mps2)
                                if self.gravity_compensated else None)

    # -- what the paper's symbols need ------------------------------------------------------
    def eta(self, t: float) -> Vector:
        return self.payload.eta(t)

    def parameters(self, t: float) -> np.ndarray:
        """`(n + 1, 10)`: the links' `pi` and the payload's `pi_p(t)` (tip frame)."""
        return np.vstack((self._links, self.payload.profile.mass(t) * self._unit))

    def payload_rate(self) -> Vector:
        return self.payload.profile.rate_kgps * self._unit

    def regressors(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> tuple[Matrix, Matrix]:
        return self.geometry.regressors(q, dq, db, ddb)

    def stacked_regressor(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        return self.geometry.stacked_regressor(q, dq, db, ddb)

    def mass_matrix(self, q: Vector, t: float) -> Matrix:
        return dyn.crba(self.chain.kinematics, self._data, q, self.parameters(t)) + np.diag(self.armature_kgm2)

    def coriolis_matrix(self, q: Vector, dq: Vector, t: float) -> Matrix:
        return dyn.coriolis_matrix(self.chain.kinematics, self._data, q, dq, self.parameters(t))

    def payload_rate_matrix(self, q: Vector, t: float) -> Matrix:
        return dyn.payload_rate_matrix(self.chain.kinematics, self._data, q, self.payload_rate())

    def mass_matrix_rate(self, q: Vector, dq: Vector, t: float) -> Matrix:
        """`dM/dt = C + C^T + F` (Property 2 with the Christoffel C)."""
        c = self.coriolis_matrix(q, dq, t)
        return c + c.T + self.payload_rate_matrix(q, t)

    def gravity(self, q: Vector, t: float) -> Vector:
        """G(q, phi(t))."""
        return dyn.gravity_torques(self.chain.kinematics, self._data, q, self.parameters(t), self.gravity_vector_mps2)

    def applied_torque(self, tau: Vector) -> Vector:
        """The command clipped to the effort limits (N m): `np.clip`'s numbers, by its two ufuncs."""
        tau = np.asarray(tau, dtype=float)
        if self.effort_limit_nm is None:
            return tau
        return np.minimum(np.maximum(tau, self._lower_limit_nm), self.effort_limit_nm)

    def driven_torque(self, q: Vector, tau: Vector) -> Vector:
        """What the joints get for the command `tau`: `applied_torque(tau)`, plus the links' own
        gravity `G(q)` where the driver compensates it (`gravity_compensated`)."""
        applied = self.applied_torque(tau)
        return applied if self._driver_gravity is None else applied + self._driver_gravity.torque(q)

    def acceleration(self, t: float, q: Vector, dq: Vector, tau: Vector) -> Vector:
        """Forward dynamics of eq. (1) with the clipped torque (`driven_torque`): Pinocchio's ABA
        (backend `pinocchio`, a batch `(B, n)` in one call), or CRBA, RNEA and a Cholesky solve
        (`numpy`, a batch arm by arm)."""
        if np.ndim(q) > 1:  # the driven torques of the batch at once (elementwise)
            tau = tau if np.shape(tau) == np.shape(q) else np.broadcast_to(tau, np.shape(q))
        return self._forward_dynamics(t, q, dq, self.driven_torque(q, tau))

    def _forward_dynamics(self, t: float, q: Vector, dq: Vector, driven: Vector) -> Vector:
        """`ddq` for the joint torques `driven`, `(n,)` or `(B, n)`: ABA where it vouches for its
        answer and the answer is finite, else the checked path (CRBA, RNEA, Cholesky) arm by arm."""
        ddq = None if self._aba is None else self._aba.acceleration(t, q, dq, driven)
        if ddq is not None:
            total = sum(ddq.tolist()) if ddq.ndim == 1 else float(ddq.sum())  # finite iff every ddq_i is
            if total - total == 0.0:
                return ddq
        if np.ndim(q) == 1:
            return self._checked_dynamics(t, q, dq, driven)
        if ddq is None:
            return np.array([self._checked_dynamics(t, *row) for row in zip(q, dq, driven)])
        ddq = np.array(ddq)
        for i in np.flatnonzero(~np.isfinite(ddq).all(axis=1)):  # the arms whose M ABA could not invert
            ddq[i] = self._checked_dynamics(t, q[i], dq[i], driven[i])
        return ddq

    def _checked_dynamics(self, t: float, q: Vector, dq: Vector, driven: Vector) -> Vector:
        return dyn.forward_dynamics(self.chain.kinematics, self._data, q, dq, driven,
                                    self.parameters(t), self.payload_rate(), self.gravity_vector_mps2,
                                    self.armature_kgm2)

    def inverse_dynamics(self, t: float, q: Vector, dq: Vector, ddq: Vector) -> Vector:
        """The torque eq. (1) needs for `ddq` at `(t, q, dq)`, effort limits aside: Pinocchio's RNEA
        (backend `pinocchio`), else `etilc_sim.model.inverse_dynamics` (M ddq + (C + F) dq + G)."""
        if self._aba is not None:
            return self._aba.torque(t, np.asarray(q, dtype=float), np.asarray(dq, dtype=float), np.asarray(ddq, dtype=float))
        return inverse_dynamics(self, t, q, dq, ddq)

    def held_step(self, config: IntegratorConfig, t: float, x: Vector, tau: Vector) -> Vector:
        """One held sample of `x = [q, dq]`, `(2 n,)` or `(B, 2 n)`: `rk4` on the array."""
        return held_step_arrays(self, config, t, x, tau)
