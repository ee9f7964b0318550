"""n-joint dynamics against Pinocchio, Properties 2 and 3, and the paper's arm as a chain.

Pinocchio (`pin`, a pinned test dependency) builds its model from the same URDF text and is the
independent reference: CRBA, RNEA, `computeCoriolisMatrix`, gravity, ABA and the joint torque
regressor. The payload is appended to Pinocchio's last body at the tip frame's placement.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from chain_fixtures import PANDA_URDF, THREE_JOINT_URDF, panda_chain, three_joint_chain, two_link_chain

from etilc_sim import PayloadProfile, TwoLinkArm, TwoLinkGeometry, inverse_dynamics
from etilc_sim import chain_dynamics as dyn
from etilc_sim.chain import transform_parameters
from etilc_sim.chain_regressor import slotine_li_regressor
from etilc_sim.errors import ModelError
from etilc_sim.model import RegressorModel, RobotModel
from etilc_sim.serial_arm import ChainPayload, ChainRegressorModel, SerialChainArm

TOL = 1e-10
N_STATES = 12
RAMP = PayloadProfile(mass0_kg=0.2, rate_kgps=0.3, radius_m=0.1)


def chains():
    return {"panda": (panda_chain(), PANDA_URDF.read_text()), "three_joint": (three_joint_chain(), THREE_JOINT_URDF)}


CHAINS = chains()


def pinocchio_model(text: str, arm: SerialChainArm | None = None, t: float = 0.0) -> pin.Model:
    """Pinocchio's model of the URDF text, with `arm`'s payload at time t appended at the tip.

    A continuous joint is declared revolute for Pinocchio, which gives it (cos q, sin q) otherwise.
    """
    model = pin.buildModelFromXML(text.replace('type="continuous"', 'type="revolute"'))
    if arm is not None:
        model.armature = np.array(arm.armature_kgm2)
        chain = arm.chain
        tip = model.frames[model.getFrameId(chain.kinematics.tip_link)]
        model.appendBodyToJoint(tip.parentJoint, pin.Inertia.FromDynamicParameters(arm.parameters(t)[-1]), tip.placement)
    return model


def random_states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield (rng.uniform(-2.5, 2.5, n), rng.normal(0.0, 1.5, n), rng.normal(0.0, 1.5, n), rng.normal(0.0, 3.0, n),
               rng.uniform(0.0, 5.0))


def full(m: np.ndarray) -> np.ndarray:
    """Pinocchio's CRBA fills the upper triangle."""
    return np.triu(m) + np.triu(m, 1).T


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_m_c_g_rnea_match_pinocchio_without_payload(name: str) -> None:
    chain, text = CHAINS[name]
    model = pinocchio_model(text)
    data = model.createData()
    kin, work = chain.kinematics, chain.create_data()
    params = np.vstack((chain.link_parameters(), np.zeros(10)))
    gravity = model.gravity.linear
    for q, dq, _, ddq, _ in random_states(chain.n_joints, 1):
        np.testing.assert_allclose(dyn.crba(kin, work, q, params), full(pin.crba(model, data, q)), rtol=0, atol=TOL)
        np.testing.assert_allclose(dyn.coriolis_matrix(kin, work, q, dq, params),
                                   pin.computeCoriolisMatrix(model, data, q, dq), rtol=0, atol=TOL)
        np.testing.assert_allclose(dyn.gravity_torques(kin, work, q, params, gravity),
                                   pin.computeGeneralizedGravity(model, data, q), rtol=0, atol=TOL)
        np.testing.assert_allclose(dyn.rnea(kin, work, q, dq, ddq, params, gravity), pin.rnea(model, data, q, dq, ddq),
                                   rtol=0, atol=TOL)


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_the_arm_with_its_payload_matches_pinocchio(name: str) -> None:
    chain, text = CHAINS[name]
    arm = SerialChainArm(chain, ChainPayload(RAMP, com_m=(0.01, -0.02, 0.03)), limit_effort=False,
                         armature_kgm2=np.linspace(0.05, 0.2, chain.n_joints))
    for q, dq, _, _, t in random_states(chain.n_joints, 2):
        model = pinocchio_model(text, arm, t)
        data = model.createData()
        tau = pin.rnea(model, data, q, dq, np.zeros(chain.n_joints))  # any torque: gravity and Coriolis
        np.testing.assert_allclose(arm.mass_matrix(q, t), full(pin.crba(model, data, q)), rtol=0, atol=TOL)
        np.testing.assert_allclose(arm.coriolis_matrix(q, dq, t), pin.computeCoriolisMatrix(model, data, q, dq),
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(arm.gravity(q, t), pin.computeGeneralizedGravity(model, data, q), rtol=0, atol=TOL)
        # ABA solves M ddq + C dq + G = tau; the plant adds F dq (eq. 1): compare with tau - F dq
        f_dq = arm.payload_rate_matrix(q, t) @ dq
        np.testing.assert_allclose(arm.acceleration(t, q, dq, tau + 0.5),
                                   pin.aba(model, data, q, dq, tau + 0.5 - f_dq), rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_regressor_at_db_equal_dq_matches_pinocchio_joint_torque_regressor(name: str) -> None:
    chain, text = CHAINS[name]
    model = pinocchio_model(text)
    data = model.createData()
    n = chain.n_joints
    gravity = model.gravity.linear
    for q, dq, _, ddq, _ in random_states(n, 3):
        y = slotine_li_regressor(chain.kinematics, chain.create_data(), q, dq, dq, ddq, gravity)
        np.testing.assert_allclose(y[:, : 10 * n], pin.computeJointTorqueRegressor(model, data, q, dq, ddq),
                                   rtol=0, atol=TOL)


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_slotine_li_regressor_is_the_polarization_of_pinocchios(name: str) -> None:
    """With the Christoffel C, C(q, v) w = C(q, w) v, so Y_SL(q, dq, db, ddb) = Y(q, 0, ddb)
    + [Y(q, dq + db, 0) - Y(q, dq, 0) - Y(q, db, 0) + Y(q, 0, 0)] / 2 (docs/n_joint_dynamics.md, 10)."""
    chain, text = CHAINS[name]
    model = pinocchio_model(text)
    data = model.createData()
    n = chain.n_joints
    zero = np.zeros(n)

    def y(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return pin.computeJointTorqueRegressor(model, data, q, v, a).copy()

    for q, dq, db, ddb, _ in random_states(n, 12):
        want = y(q, zero, ddb) + 0.5 * (y(q, dq + db, zero) - y(q, dq, zero) - y(q, db, zero) + y(q, zero, zero))
        got = slotine_li_regressor(chain.kinematics, chain.create_data(), q, dq, db, ddb, model.gravity.linear)
        np.testing.assert_allclose(got[:, : 10 * n], want, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_property2_dm_dt_minus_2c_minus_f_is_skew(name: str) -> None:
    """dM/dt by central differences of M along (q + h dq, t + h), independent of C."""
    chain, _ = CHAINS[name]
    arm = SerialChainArm(chain, ChainPayload(RAMP, com_m=(0.0, 0.0, 0.05)), armature_kgm2=np.full(chain.n_joints, 0.1))
    h = 1e-6
    for q, dq, _, _, t in random_states(chain.n_joints, 4):
        m_dot = (arm.mass_matrix(q + h * dq, t + h) - arm.mass_matrix(q - h * dq, t - h)) / (2.0 * h)
        n = m_dot - 2.0 * arm.coriolis_matrix(q, dq, t) - arm.payload_rate_matrix(q, t)
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-8)
        np.testing.assert_allclose(arm.mass_matrix_rate(q, dq, t), m_dot, atol=1e-8)
        assert np.max(np.abs(n)) > 1e-3  # not trivially zero


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_coriolis_is_christoffel_symmetric_and_linear_in_dq(name: str) -> None:
    chain, _ = CHAINS[name]
    arm = SerialChainArm(chain, ChainPayload(RAMP))
    for q, v, w, _, t in random_states(chain.n_joints, 5):
        np.testing.assert_allclose(arm.coriolis_matrix(q, v, t) @ w, arm.coriolis_matrix(q, w, t) @ v, atol=TOL)
        np.testing.assert_allclose(arm.coriolis_matrix(q, 2.0 * v - w, t),
                                   2.0 * arm.coriolis_matrix(q, v, t) - arm.coriolis_matrix(q, w, t), atol=TOL)


@pytest.mark.parametrize("name", sorted(CHAINS))
@pytest.mark.parametrize("profile", [RAMP, PayloadProfile(mass0_kg=0.75, rate_kgps=0.0), PayloadProfile(2.0, -0.3)])
def test_property3_phi_theta_plus_w_eta(name: str, profile: PayloadProfile) -> None:
    """Phi theta + W eta = M ddb + C db + F (db/2 + dq/2) + G, db and dq separate (eq. 2)."""
    chain, _ = CHAINS[name]
    arm = SerialChainArm(chain, ChainPayload(profile, com_m=(0.02, 0.0, 0.04)),
                         armature_kgm2=np.linspace(0.2, 0.05, chain.n_joints))
    for q, dq, db, ddb, t in random_states(chain.n_joints, 6):
        phi, w = arm.regressors(q, dq, db, ddb)
        assert phi.shape == (chain.n_joints, 11 * chain.n_joints) and w.shape == (chain.n_joints, 20)
        lhs = (arm.mass_matrix(q, t) @ ddb + arm.coriolis_matrix(q, dq, t) @ db
               + arm.payload_rate_matrix(q, t) @ (0.5 * db + 0.5 * dq) + arm.gravity(q, t))
        np.testing.assert_allclose(phi @ arm.theta + w @ arm.eta(t), lhs, rtol=0, atol=TOL)


def test_property1_mass_matrix_symmetric_positive_definite() -> None:
    arm = SerialChainArm(panda_chain(), ChainPayload(RAMP))
    for q, _, _, _, t in random_states(7, 7):
        m = arm.mass_matrix(q, t)
        np.testing.assert_array_equal(m, m.T)
        assert np.min(np.linalg.eigvalsh(m)) > 0.0


def test_forward_dynamics_inverts_eq1() -> None:
    arm = SerialChainArm(three_joint_chain(), ChainPayload(RAMP), limit_effort=False, armature_kgm2=np.full(3, 0.1))
    rng = np.random.default_rng(8)
    for q, dq, _, _, t in random_states(3, 8):
        tau = rng.normal(0.0, 5.0, 3)
        ddq = arm.acceleration(t, q, dq, tau)
        np.testing.assert_allclose(inverse_dynamics(arm, t, q, dq, ddq), tau, rtol=0, atol=1e-9)


def test_effort_limits_clip_the_applied_torque() -> None:
    chain = panda_chain()
    arm = SerialChainArm(chain, ChainPayload(RAMP))
    q, dq = np.full(7, 0.3), np.zeros(7)
    command = np.array([200.0, -100.0, 50.0, 90.0, -20.0, 5.0, 13.0])
    limits = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    np.testing.assert_array_equal(arm.applied_torque(command), np.clip(command, -limits, limits))
    clipped = np.clip(command, -limits, limits)
    np.testing.assert_allclose(arm.acceleration(1.0, q, dq, command), arm.acceleration(1.0, q, dq, clipped))


def test_the_models_satisfy_the_protocols_and_the_controller_knows_kinematics_only() -> None:
    arm = SerialChainArm(panda_chain(), ChainPayload(RAMP))
    assert isinstance(arm, RobotModel)
    assert isinstance(arm.geometry, RegressorModel)
    assert (arm.n_joints, arm.n_theta, arm.n_eta) == (7, 77, 20)  # 10 per link, 1 armature per joint; payload
    controller_side = ChainRegressorModel(arm.chain.kinematics)
    assert not hasattr(controller_side, "theta") and not hasattr(controller_side.kinematics, "bodies")
    q = np.linspace(-1.0, 1.0, 7)
    for got, want in zip(controller_side.regressors(q, q, -q, 2 * q), arm.regressors(q, q, -q, 2 * q)):
        np.testing.assert_array_equal(got, want)


def test_the_chain_is_immutable() -> None:
    chain = panda_chain()
    with pytest.raises(ValueError, match="read-only"):
        chain.kinematics.axes[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        chain.bodies[0].parameters[0] = 1.0
    arm = SerialChainArm(chain)
    with pytest.raises(ValueError, match="read-only"):
        arm.theta[0] = 0.0


def test_transform_parameters_matches_pinocchio_se3_action() -> None:
    rng = np.random.default_rng(9)
    inertia = pin.Inertia.Random()
    placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    want = placement.act(inertia).toDynamicParameters()
    got = transform_parameters(placement.rotation, placement.translation, inertia.toDynamicParameters())
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_a_non_physical_mass_matrix_is_refused() -> None:
    chain = three_joint_chain()
    arm = SerialChainArm(chain, ChainPayload(PayloadProfile(mass0_kg=0.0, rate_kgps=-50.0)))
    with pytest.raises(ModelError, match="not positive definite"):
        arm.acceleration(5.0, np.zeros(3), np.zeros(3), np.zeros(3))


# -- the paper's arm as an instance of the general model ------------------------------------
TWO_LINK_CASES = {
    "ramp, no gravity": (0.0, PayloadProfile(0.0, 0.3, 0.1)),
    "ramp, gravity": (9.81, PayloadProfile(0.0, 0.3, 0.1)),
    "constant, gravity": (9.81, PayloadProfile(0.75, 0.0, 0.1)),
    "draining, gravity": (9.81, PayloadProfile(2.0, -0.3, 0.1)),
}


@pytest.mark.parametrize("case", sorted(TWO_LINK_CASES))
def test_the_paper_arm_as_a_chain_reproduces_two_link(case: str) -> None:
    """tests/data/paper_two_link.urdf (p1, p2, p3 of eq. 48) with gravity along -y: the same
    M, C, F, G, forward dynamics and Phi theta + W eta as two_link.py, to round-off."""
    g, profile = TWO_LINK_CASES[case]
    arm = SerialChainArm(two_link_chain(), ChainPayload(profile), gravity=(0.0, -g, 0.0))
    paper = TwoLinkArm(geometry=TwoLinkGeometry(l1_m=1.0, l2_m=0.6, gravity_mps2=g), payload=profile)
    rng = np.random.default_rng(10)
    for q, dq, db, ddb, t in random_states(2, 11):
        np.testing.assert_allclose(arm.mass_matrix(q, t), paper.mass_matrix(q, t), rtol=0, atol=1e-13)
        np.testing.assert_allclose(arm.coriolis_matrix(q, dq, t), paper.coriolis_matrix(q, dq, t), rtol=0, atol=1e-13)
        np.testing.assert_allclose(arm.payload_rate_matrix(q, t), paper.payload_rate_matrix(q, t), rtol=0, atol=1e-13)
        np.testing.assert_allclose(arm.gravity(q, t), paper.gravity(q, t), rtol=0, atol=1e-12)
        tau = rng.normal(0.0, 3.0, 2)
        np.testing.assert_allclose(arm.acceleration(t, q, dq, tau), paper.acceleration(t, q, dq, tau), rtol=0, atol=1e-12)
        phi, w = arm.regressors(q, dq, db, ddb)
        phi_p, w_p = paper.regressors(q, dq, db, ddb)
        np.testing.assert_allclose(phi @ arm.theta + w @ arm.eta(t), phi_p @ paper.theta + w_p @ paper.eta(t),
                                   rtol=0, atol=1e-12)
