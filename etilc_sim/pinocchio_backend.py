"""Pinocchio's C++ for the two per-sample hot spots of a serial chain: the plant's forward dynamics
(ABA) and the controller's regressors (Property 3). The same quantities as `chain_dynamics` and
`chain_regressor` (tests/test_pinocchio_backend.py: 1e-10), measured about 15x and 8x faster for
the Panda (docs/per_sample.md).

The Pinocchio model is built from the `ChainKinematics` (and, for the plant, the bodies'
inertial parameters), not from the URDF again, so that both are the same chain whatever the URDF
held (fixed links merged, side branches locked). Joint i of the chain is Pinocchio's joint i + 1
(0 is the universe); the payload sits in the tip frame, a fixed placement in the last body.

- Forward dynamics: the payload `pi_p(t)` is added to the last body (linear in the parameters:
  `pi_n + m_p(t) X(unit)`, X the tip's placement), the armature is Pinocchio's `armature`, and
  `F dq` of eq. (1) enters on the torque's side, `ddq = ABA(q, dq, tau - F dq)`, with
  `F dq = J_n^T I(dpi_p) J_n dq` the RNEA of a model whose only inertia is `dpi_p` on the last
  body, at zero velocity and acceleration dq (a batch: `rneaInParallel`, `abaInParallel`).
- The Slotine-Li regressor by polarization of the velocity terms, two joint torque regressors:
  with `Y(v, a; g)` RNEA's regressor at base acceleration `-g`, quadratic in v, linear in a and g,
  `Y_SL(q, dq, db, ddb) = [Y(dq + db, 4 ddb; 4 g) - Y(dq - db, 0; 0)] / 4
  = Y((dq + db) / 2, ddb; g) - Y((dq - db) / 2, 0; 0)`, since
  `Y(u) - Y(w)` of the quadratic part is `4 C(q, dq) db`'s regressor for `u, w = dq +- db` and
  C is Christoffel-consistent (`C(q, v) w = C(q, w) v`).
"""

from __future__ import annotations

import itertools

import numpy as np

from etilc_sim.chain import N_PARAMETERS, ChainKinematics, transform_parameters
from etilc_sim.chain_regressor import inertia_regressor
from etilc_sim.errors import ModelError
from etilc_sim.model import Matrix, Vector

pin = None  # imported by the first model built (`_require`): a run of the two-link arm never loads it
_WORLD = None


def _require() -> None:
    """Import Pinocchio, a run-time dependency (pyproject.toml); say what to install when it is missing."""
    global pin, _WORLD
    if pin is not None:
        return
    try:
        import pinocchio
    except ImportError as err:  # pragma: no cover - pin is installed with etilc
        raise ModelError("the serial-chain plant and regressors need Pinocchio: pip install pin==4.1.0") from err
    pin = pinocchio
    _WORLD = pinocchio.Convention.WORLD  # abaInParallel's convention: one arm and a batch the same numbers


def _revolute(axis: Vector) -> object:
    """Pinocchio's revolute joint about `axis` (the aligned kinds where the axis is one)."""
    for i, kind in enumerate((pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)):
        unit = np.zeros(3)
        unit[i] = 1.0
        if np.array_equal(axis, unit):
            return kind()
    return pin.JointModelRevoluteUnaligned(np.asarray(axis, dtype=float))


def build_model(kinematics: ChainKinematics, gravity: Vector, parameters: np.ndarray | None = None) -> object:
    """A `pin.Model` of the chain: joint i + 1 is the chain's joint i at its origin; body i has
    `parameters[i]` (Pinocchio's order, about its frame's origin), or none (kinematics only)."""
    _require()
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))
    parent = 0
    for i, joint in enumerate(kinematics.joints):
        origin = np.asarray(joint.origin, dtype=float)
        parent = model.addJoint(parent, _revolute(joint.axis), pin.SE3(origin[:3, :3], origin[:3, 3]), joint.name)
        if parameters is not None:
            model.appendBodyToJoint(parent, pin.Inertia.FromDynamicParameters(np.asarray(parameters[i], dtype=float)),
                                    pin.SE3.Identity())
    return model


def _tip_transform(kinematics: ChainKinematics) -> tuple[Matrix, Vector]:
    tip = np.asarray(kinematics.tip_origin, dtype=float)
    return tip[:3, :3], tip[:3, 3]


def tip_parameter_map(kinematics: ChainKinematics) -> Matrix:
    """`(10, 10)`: a body's `pi` in the tip frame -> the same body's `pi` in the last body's frame
    (`transform_parameters` is linear in `pi`)."""
    rotation, translation = _tip_transform(kinematics)
    return np.column_stack([transform_parameters(rotation, translation, e) for e in np.eye(N_PARAMETERS)])


def is_physical(parameters: Vector) -> bool:
    """Whether a body's `pi` is a physical rigid body: its 6x6 spatial inertia positive semi-definite."""
    from etilc_sim.chain import spatial_inertia

    matrix = spatial_inertia(np.asarray(parameters, dtype=float))
    return bool(np.linalg.eigvalsh(matrix).min() >= -1e-12 * max(1.0, float(np.abs(matrix).max())))


class PinocchioForwardDynamics:
    """`ddq` of eq. (1) by ABA for a chain with its links' `pi`, armature, gravity and a payload
    `pi_p(t) = m_p(t) unit` in the tip frame whose rate `dpi_p = rate unit` gives `F`. One model and
    one data per instance: one simulator each.

    `F dq = J_n^T I(dpi_p) J_n dq` is the mass matrix of a chain whose only inertia is `dpi_p` on
    the last body, times dq: RNEA of that "rate model" at zero velocity, acceleration dq and no
    gravity. It enters ABA on the torque's side, `ddq = ABA(q, dq, tau - F dq)`. One arm `(n,)` is
    Pinocchio's `rnea` and `aba` (world convention); a batch `(B, n)` is `rneaInParallel` and
    `abaInParallel` on one thread, the same C++ over the batch's columns without a Python call
    per arm (each row equals the one-arm result to the bit).

    ABA solves with M without checking it: `acceleration` answers None where it cannot vouch that
    M is positive definite (a link that is not a physical body, a payload mass below zero), and
    the caller checks that the result is finite (a singular M gives one that is not)."""

    def __init__(self, kinematics: ChainKinematics, links: np.ndarray, unit: Vector, gravity: Vector,
                 armature: Vector, mass: object, rate_kgps: float) -> None:
        self.model = build_model(kinematics, gravity, links)
        self.model.armature = np.asarray(armature, dtype=float)
        self.data = self.model.createData()
        self.n = n = kinematics.n_joints
        self._mass = mass  # t -> m_p(t)
        to_body = tip_parameter_map(kinematics)
        self._last = np.asarray(links[-1], dtype=float)
        self._unit = to_body @ np.asarray(unit, dtype=float)  # the payload per kg, in the last body's frame
        self._rate_model = None
        if rate_kgps != 0.0:
            self._rate_model = build_model(kinematics, np.zeros(3))  # massless links (Pinocchio's zero inertia)
            self._rate_model.inertias[n] = pin.Inertia.FromDynamicParameters(rate_kgps * self._unit)
            self._rate_data = self._rate_model.createData()
        self._zero = np.zeros(n)
        self._pools: tuple[object, object, object | None] | None = None  # `_batch`: made at the first batch
        self._still = np.zeros((n, 0))  # the batch's zero velocities, (n, B)
        self._t: float | None = None
        self._mass_t = 0.0
        self.physical_links = all(is_physical(pi) for pi in links) and bool(np.all(self.model.armature >= 0.0))

    def __getstate__(self) -> dict[str, object]:
        """A copy (pickle, deepcopy) makes its own pools: a pool's model is not the copied model."""
        return {**self.__dict__, "_pools": None}

    def _batch(self) -> tuple[object, object, object | None]:
        """The batch's `ModelPool`s (one model and one data each, one thread), the model's and the
        rate model's, and the pool's own model (whose payload `_payload_at` keeps with this one)."""
        if self._pools is None:
            pool = pin.ModelPool(self.model, 1)
            rate = None if self._rate_model is None else pin.ModelPool(self._rate_model, 1)
            self._pools = (pool, pool.getModel(0), rate)
        return self._pools

    def _payload_at(self, t: float) -> None:
        """The last body's inertia with the payload at t (RK4's two middle stages share it)."""
        if t != self._t:
            self._mass_t = self._mass(t)
            inertia = pin.Inertia.FromDynamicParameters(self._last + self._mass_t * self._unit)
            self.model.inertias[self.n] = inertia
            if self._pools is not None:
                self._pools[1].inertias[self.n] = inertia
            self._t = t

    def rate_torque(self, q: Vector, dq: Vector) -> Vector | None:
        """`F dq` (N m), `(n,)` or `(B, n)`; None without a payload rate."""
        if self._rate_model is None:
            return None
        if q.ndim == 1:
            return pin.rnea(self._rate_model, self._rate_data, q, self._zero, dq)
        out = np.empty((self.n, q.shape[0]))
        if self._still.shape != out.shape:
            self._still = np.zeros(out.shape)
        pin.rneaInParallel(1, self._batch()[2], q.T, self._still, dq.T, out)
        return out.T

    def torque(self, t: float, q: Vector, dq: Vector, ddq: Vector) -> Vector:
        """Eq. (1)'s left-hand side by RNEA: `M ddq + C dq + F dq + G` (armature and payload at t
        included; `F dq` from `rate_torque`, as in `acceleration`)."""
        self._payload_at(t)
        tau = np.array(pin.rnea(self.model, self.data, q, dq, ddq))
        rate = self.rate_torque(q, dq)
        return tau if rate is None else tau + rate

    def acceleration(self, t: float, q: Vector, dq: Vector, tau: Vector) -> Vector | None:
        """ABA's `ddq`, `(n,)` or `(B, n)`, or None where M may not be positive definite."""
        self._payload_at(t)
        if self._mass_t < 0.0 or not self.physical_links:
            return None
        rate = self.rate_torque(q, dq)
        if rate is not None:
            tau = tau - rate
        if q.ndim == 1:
            return pin.aba(self.model, self.data, q, dq, tau, _WORLD)
        out = np.empty((self.n, q.shape[0]))
        pin.abaInParallel(1, self._batch()[0], q.T, dq.T, tau.T, out)
        return out.T


class PinocchioRegressor:
    """`Y_SL` (n, 10 (n + 1)) and the payload-rate columns (n, 10) of `chain_regressor`, from two
    joint torque regressors and the last joint's Jacobian. Kinematics and gravity only."""

    def __init__(self, kinematics: ChainKinematics, gravity: Vector) -> None:
        gravity = np.asarray(gravity, dtype=float)
        self.n = kinematics.n_joints
        self._model_g = build_model(kinematics, gravity)
        self._model_0 = build_model(kinematics, np.zeros(3))
        self._data_g = self._model_g.createData()
        self._data_0 = self._model_0.createData()
        self._to_body = tip_parameter_map(kinematics)
        self._zero = np.zeros(self.n)

    def slotine_li(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        """`(n, 10 (n + 1))`: `Y pi = M ddb + C(q, dq) db + G`, the payload's block last (tip frame)."""
        out = np.empty((self.n, N_PARAMETERS * (self.n + 1)))
        links = N_PARAMETERS * self.n
        self.regressor_into(out[:, :links], out[:, links:], None, q, dq, db, ddb)
        return out

    def regressor_into(self, links: Matrix, payload: Matrix, rate: Matrix | None, q: Vector, dq: Vector, db: Vector,
                       ddb: Vector) -> None:
        """`Y_SL`'s links' columns into `links` `(n, 10 n)`, its payload's (tip frame) into `payload`
        `(n, 10)`, and `payload_rate(q, (dq + db) / 2)` into `rate` `(n, 10)` (unless None); `(B, n)`
        inputs and `(B, n, .)` outs for a batch (Pinocchio arm by arm, the rest on the batch).

        The polarization with the velocities halved, `Y_SL = Y(u / 2, ddb; g) - Y(w / 2, 0; 0)`
        (`u, w = dq +- db`): each term a quarter of `Y(u, 4 ddb; 4 g)`, `Y(w, 0; 0)` exactly (powers of 2)."""
        n = self.n
        xi, down = 0.5 * (dq + db), 0.5 * (dq - db)
        if q.ndim == 1:
            jacobian = self._arm(q, xi, ddb, down, links, rate is not None)
        else:
            difference = np.empty(links.shape)  # contiguous: Pinocchio's rows are subtracted into it at half the cost
            jacobian = list(map(self._arm, q, xi, ddb, down, difference, itertools.repeat(rate is not None)))
            links[...] = difference
        # the payload rides the last body: its columns are the last body's, through the tip placement
        np.matmul(links[..., N_PARAMETERS * (n - 1) :], self._to_body, out=payload)
        if rate is not None:
            self._rate_into(rate, np.array(jacobian), xi)

    def _arm(self, q: Vector, xi: Vector, ddb: Vector, down: Vector, links: Matrix, with_rate: bool) -> Matrix | None:
        """One arm's C++: `Y_SL`'s links' columns into `links`; the last joint's Jacobian, or None."""
        regressor = pin.computeJointTorqueRegressor
        np.subtract(regressor(self._model_g, self._data_g, q, xi, ddb),
                    regressor(self._model_0, self._data_0, q, down, self._zero), out=links)
        return self._jacobian(q) if with_rate else None

    def payload_rate(self, q: Vector, xi: Vector) -> Matrix:
        """`(n, 10)`: `F xi = J_n^T Y(J_n xi) X dpi_p` (local frame of the last body); `(B, n, 10)`
        for `(B, n)` inputs (the Jacobian arm by arm)."""
        out = np.empty(q.shape + (N_PARAMETERS,))
        jacobian = self._jacobian(q) if q.ndim == 1 else np.array([self._jacobian(row) for row in q])
        self._rate_into(out, jacobian, xi)
        return out

    def _rate_into(self, out: Matrix, jacobian: Matrix, xi: Vector) -> None:
        """`payload_rate` into `out` from the last joint's Jacobian, `(6, n)` in its frame, or `(B, 6, n)`."""
        velocity = (jacobian @ xi[..., None])[..., 0]  # J_n xi as a one-column product (the numbers of `J_n @ xi`)
        np.matmul(np.swapaxes(jacobian, -1, -2), inertia_regressor(velocity) @ self._to_body, out=out)

    def _jacobian(self, q: Vector) -> Matrix:
        return pin.computeJointJacobian(self._model_0, self._data_0, q, self.n)


class NominalGravity:
    """`G(q)` of the chain's own links, the URDF's inertial parameters without a payload, by
    Pinocchio's `computeGeneralizedGravity`: what a driver that compensates gravity (Franka's FCI)
    adds to every command, and what a controller knows of the arm's weight (`arm.gravity_compensated`,
    `arm.idle: hold`). One model and one data per instance: one user each."""

    def __init__(self, kinematics: ChainKinematics, links: np.ndarray, gravity: Vector) -> None:
        self.model = build_model(kinematics, gravity, links)
        self.data = self.model.createData()

    def torque(self, q: Vector) -> Vector:
        """`G(q)` (N m), `(n,)`; a batch `(B, n)` of positions gives `(B, n)`, arm by arm."""
        if np.ndim(q) > 1:
            return np.stack([self.torque(row) for row in q])
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float)).copy()
