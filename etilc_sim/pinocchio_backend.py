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
  `F dq` of eq. (1) enters as the external wrench `-I(dpi_p) v_n` on the last body (then
  `J_n^T f = -F dq`).
- The Slotine-Li regressor by polarization of the velocity terms, two joint torque regressors:
  with `Y(v, a; g)` RNEA's regressor at base acceleration `-g`, quadratic in v, linear in a and g,
  `Y_SL(q, dq, db, ddb) = [Y(dq + db, 4 ddb; 4 g) - Y(dq - db, 0; 0)] / 4`, since
  `Y(u) - Y(w)` of the quadratic part is `4 C(q, dq) db`'s regressor for `u, w = dq +- db` and
  C is Christoffel-consistent (`C(q, v) w = C(q, w) v`).
"""

from __future__ import annotations

import numpy as np

from etilc_sim.chain import N_PARAMETERS, ChainKinematics, transform_parameters
from etilc_sim.chain_regressor import inertia_regressor
from etilc_sim.errors import ModelError
from etilc_sim.model import Matrix, Vector

pin = None  # imported by the first model built (`_require`): a run of the two-link arm never loads it


def _require() -> None:
    """Import Pinocchio, a run-time dependency (pyproject.toml); say what to install when it is missing."""
    global pin
    if pin is not None:
        return
    try:
        import pinocchio
    except ImportError as err:  # pragma: no cover - pin is installed with etilc
        raise ModelError("the serial-chain plant and regressors need Pinocchio: pip install pin==4.1.0") from err
    pin = pinocchio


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

    ABA solves with M without checking it: `acceleration` answers None where it cannot vouch that
    M is positive definite (a link that is not a physical body, a payload mass below zero, or a
    result that is not finite, as a singular M gives), and the caller takes the checked path."""

    def __init__(self, kinematics: ChainKinematics, links: np.ndarray, unit: Vector, gravity: Vector,
                 armature: Vector, mass: object, rate_kgps: float) -> None:
        self.model = build_model(kinematics, gravity, links)
        self.model.armature = np.asarray(armature, dtype=float)
        self.data = self.model.createData()
        self.n = kinematics.n_joints
        self._mass = mass  # t -> m_p(t)
        to_body = tip_parameter_map(kinematics)
        self._last = np.asarray(links[-1], dtype=float)
        self._unit = to_body @ np.asarray(unit, dtype=float)  # the payload per kg, in the last body's frame
        self._rate_inertia = (pin.Inertia.FromDynamicParameters(rate_kgps * self._unit) if rate_kgps != 0.0 else None)
        self._fext = pin.StdVec_Force()
        for _ in range(self.n + 1):
            self._fext.append(pin.Force.Zero())
        self._t: float | None = None
        self._mass_t = 0.0
        self.physical_links = all(is_physical(pi) for pi in links) and bool(np.all(self.model.armature >= 0.0))

    def _payload_at(self, t: float) -> None:
        """The last body's inertia with the payload at t (RK4's two middle stages share it)."""
        if t != self._t:
            self._mass_t = self._mass(t)
            self.model.inertias[self.n] = pin.Inertia.FromDynamicParameters(self._last + self._mass_t * self._unit)
            self._t = t

    def torque(self, t: float, q: Vector, dq: Vector, ddq: Vector) -> Vector:
        """Eq. (1)'s left-hand side by RNEA: `M ddq + C dq + F dq + G` (armature and payload at t
        included; `F dq` as the wrench `-I(dpi_p) v_n` on the last body, as in `acceleration`)."""
        model, data, n = self.model, self.data, self.n
        self._payload_at(t)
        if self._rate_inertia is None:
            return np.array(pin.rnea(model, data, q, dq, ddq))
        pin.forwardKinematics(model, data, q, dq)
        self._fext[n] = -(self._rate_inertia * data.v[n])
        return np.array(pin.rnea(model, data, q, dq, ddq, self._fext))

    def acceleration(self, t: float, q: Vector, dq: Vector, tau: Vector) -> Vector | None:
        model, data, n = self.model, self.data, self.n
        self._payload_at(t)
        if self._mass_t < 0.0 or not self.physical_links:
            return None
        if self._rate_inertia is None:
            ddq = pin.aba(model, data, q, dq, tau)
        else:
            pin.forwardKinematics(model, data, q, dq)
            self._fext[n] = -(self._rate_inertia * data.v[n])  # -I(dpi_p) v_n: J_n^T of it is -F dq
            ddq = pin.aba(model, data, q, dq, tau, self._fext)
        total = sum(ddq.tolist())  # finite iff every ddq_i is (a check only: a quarter of ddq.sum()'s cost)
        return ddq if total - total == 0.0 else None


class PinocchioRegressor:
    """`Y_SL` (n, 10 (n + 1)) and the payload-rate columns (n, 10) of `chain_regressor`, from two
    joint torque regressors and the last joint's Jacobian. Kinematics and gravity only."""

    def __init__(self, kinematics: ChainKinematics, gravity: Vector) -> None:
        gravity = np.asarray(gravity, dtype=float)
        self.n = kinematics.n_joints
        self._model_4g = build_model(kinematics, 4.0 * gravity)
        self._model_0 = build_model(kinematics, np.zeros(3))
        self._data_4g = self._model_4g.createData()
        self._data_0 = self._model_0.createData()
        self._to_body = tip_parameter_map(kinematics)
        self._zero = np.zeros(self.n)

    def slotine_li(self, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> Matrix:
        """`(n, 10 (n + 1))`: `Y pi = M ddb + C(q, dq) db + G`, the payload's block last (tip frame)."""
        out = np.empty((self.n, N_PARAMETERS * (self.n + 1)))
        self.slotine_li_into(out, q, dq, db, ddb)
        return out

    def slotine_li_into(self, out: Matrix, q: Vector, dq: Vector, db: Vector, ddb: Vector) -> None:
        """`slotine_li` written into the first `10 (n + 1)` columns of `out`; `(B, n)` inputs and a
        `(B, n, m)` out for a batch (Pinocchio's two regressors arm by arm, the rest on the batch)."""
        n = self.n
        up_v, down_v, up_a = dq + db, dq - db, 4.0 * ddb
        links = out[..., : N_PARAMETERS * n]
        difference = np.empty(links.shape)  # contiguous: Pinocchio's rows are subtracted into it at half the cost
        if np.ndim(q) == 1:
            np.subtract(self._up(q, up_v, up_a), self._down(q, down_v), out=difference)
        else:
            for qi, ui, ai, di, row in zip(q, up_v, up_a, down_v, difference):
                np.subtract(self._up(qi, ui, ai), self._down(qi, di), out=row)
        np.multiply(difference, 0.25, out=links)
        # the payload rides the last body: its columns are the last body's, through the tip placement
        np.matmul(links[..., N_PARAMETERS * (n - 1) :], self._to_body,
                  out=out[..., N_PARAMETERS * n : N_PARAMETERS * (n + 1)])

    def _up(self, q: Vector, v: Vector, a: Vector) -> Matrix:
        return pin.computeJointTorqueRegressor(self._model_4g, self._data_4g, q, v, a)

    def _down(self, q: Vector, v: Vector) -> Matrix:
        return pin.computeJointTorqueRegressor(self._model_0, self._data_0, q, v, self._zero)

    def payload_rate(self, q: Vector, xi: Vector) -> Matrix:
        """`(n, 10)`: `F xi = J_n^T Y(J_n xi) X dpi_p` (local frame of the last body); `(B, n, 10)`
        for `(B, n)` inputs (the Jacobian arm by arm)."""
        # (6, n) in the last body's frame, or (B, 6, n); J_n xi as a one-column product (the numbers of `J_n @ xi`)
        jacobian = self._jacobian(q) if np.ndim(q) == 1 else np.stack([self._jacobian(row) for row in q])
        velocity = (jacobian @ xi[..., None])[..., 0]
        return np.swapaxes(jacobian, -1, -2) @ (inertia_regressor(velocity) @ self._to_body)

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
