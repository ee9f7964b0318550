"""The two-link arm of section VI: Properties 1-3 of the paper, eq. (48), (49) and (55)."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_sim import PayloadProfile, TwoLinkArm, TwoLinkGeometry, inverse_dynamics
from etilc_sim.errors import ModelError
from etilc_sim.model import RegressorModel, RobotModel

N_STATES = 25


def make_arm(gravity: float = 0.0, mass0: float = 0.0, rate: float = 0.3) -> TwoLinkArm:
    return TwoLinkArm(
        geometry=TwoLinkGeometry(l1_m=1.0, l2_m=0.6, gravity_mps2=gravity),
        payload=PayloadProfile(mass0_kg=mass0, rate_kgps=rate, radius_m=0.1),
    )


ARMS = {
    "ramp, no gravity": make_arm(),
    "ramp, gravity": make_arm(gravity=9.81),
    "constant, no gravity": make_arm(mass0=0.75, rate=0.0),
    "constant, gravity": make_arm(gravity=9.81, mass0=0.75, rate=0.0),
    "draining, gravity": make_arm(gravity=9.81, mass0=2.0, rate=-0.3),
}


def random_states(seed: int, n: int = N_STATES):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.normal(0.0, 2.0, 2)
        db = rng.normal(0.0, 2.0, 2)
        ddb = rng.normal(0.0, 5.0, 2)
        t = rng.uniform(0.0, 5.0)
        yield q, dq, db, ddb, t


def mdot_central_difference(arm: TwoLinkArm, q: np.ndarray, dq: np.ndarray, t: float, h: float = 1e-6) -> np.ndarray:
    """dM/dt along the motion, by central differences of M alone (independent of mass_matrix_rate)."""
    return (arm.mass_matrix(q + dq * h, t + h) - arm.mass_matrix(q - dq * h, t - h)) / (2.0 * h)


def test_satisfies_the_protocols() -> None:
    arm = make_arm()
    assert isinstance(arm, RobotModel)
    assert isinstance(arm.geometry, RegressorModel)
    assert (arm.n_joints, arm.n_theta, arm.n_eta) == (2, 3, 4)
    np.testing.assert_array_equal(arm.theta, [3.4, 0.2, 0.15])


@pytest.mark.parametrize("name", sorted(ARMS))
def test_property1_mass_matrix_symmetric_positive_definite(name: str) -> None:
    arm = ARMS[name]
    for q, _, _, _, t in random_states(1):
        m = arm.mass_matrix(q, t)
        assert m.shape == (2, 2)
        np.testing.assert_array_equal(m, m.T)
        assert np.min(np.linalg.eigvalsh(m)) > 0.0


def test_property1_smallest_eigenvalue_above_the_sampling_bound() -> None:
    """The implicit sampling uses inertia_bound_kgm2 = 0.1 as a lower bound of eig(M)."""
    arm = make_arm()
    for q2 in np.linspace(-np.pi, np.pi, 73):
        for t in (0.0, 2.5, 5.0):
            assert np.min(np.linalg.eigvalsh(arm.mass_matrix(np.array([0.0, q2]), t))) > 0.1


@pytest.mark.parametrize("name", sorted(ARMS))
def test_mass_matrix_rate_matches_central_differences(name: str) -> None:
    arm = ARMS[name]
    for q, dq, _, _, t in random_states(2):
        fd = mdot_central_difference(arm, q, dq, t)
        np.testing.assert_allclose(arm.mass_matrix_rate(q, dq, t), fd, rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_property2_skew_symmetry(name: str) -> None:
    """Mdot - 2C - F is skew-symmetric, with Mdot from finite differences of M."""
    arm = ARMS[name]
    for q, dq, _, _, t in random_states(3):
        mdot = mdot_central_difference(arm, q, dq, t)
        s = mdot - 2.0 * arm.coriolis_matrix(q, dq, t) - arm.payload_rate_matrix(q, t)
        np.testing.assert_allclose(s + s.T, 0.0, rtol=0, atol=1e-7)
        # the same with the analytic rate, to round-off
        s = arm.mass_matrix_rate(q, dq, t) - 2.0 * arm.coriolis_matrix(q, dq, t) - arm.payload_rate_matrix(q, t)
        np.testing.assert_allclose(s + s.T, 0.0, rtol=0, atol=1e-12)


def test_property2_would_fail_without_f() -> None:
    """The check above is sensitive: Mdot - 2C alone is not skew when the payload changes."""
    arm = make_arm()
    q, dq, t = np.array([0.3, 0.7]), np.array([0.5, -0.2]), 1.0
    s = mdot_central_difference(arm, q, dq, t) - 2.0 * arm.coriolis_matrix(q, dq, t)
    assert np.max(np.abs(s + s.T)) > 1e-2


def property3_lhs(arm: TwoLinkArm, q, dq, db, ddb, t) -> np.ndarray:
    return (
        arm.mass_matrix(q, t) @ ddb
        + arm.coriolis_matrix(q, dq, t) @ db
        + arm.payload_rate_matrix(q, t) @ (0.5 * db + 0.5 * dq)
        + arm.gravity(q, t)
    )


@pytest.mark.parametrize("name", sorted(ARMS))
def test_property3_linear_parameterization(name: str) -> None:
    """Phi theta + W eta(t) = M ddb + C db + F (db/2 + dq/2) + G, eq. (2) with (49)."""
    arm = ARMS[name]
    for q, dq, db, ddb, t in random_states(4):
        phi, w = arm.regressors(q, dq, db, ddb)
        assert phi.shape == (2, 3) and w.shape == (2, 4)
        lhs = property3_lhs(arm, q, dq, db, ddb, t)
        rhs = phi @ arm.theta + w @ arm.eta(t)
        np.testing.assert_allclose(rhs, lhs, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(lhs)))))


def test_controller_regressors_are_the_geometry_s() -> None:
    arm = make_arm(gravity=9.81)
    q, dq, db, ddb = np.array([0.1, 0.2]), np.array([0.3, 0.4]), np.array([0.5, 0.6]), np.array([0.7, 0.8])
    phi_a, w_a = arm.regressors(q, dq, db, ddb)
    phi_g, w_g = TwoLinkGeometry(gravity_mps2=9.81).regressors(q, dq, db, ddb)
    np.testing.assert_array_equal(phi_a, phi_g)
    np.testing.assert_array_equal(w_a, w_g)


@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_lumped_regressor_for_a_constant_payload(gravity: float) -> None:
    """W_r(q, dq, db, ddb) theta_r = M ddb + C db + G when the payload is constant (eq. 55)."""
    arm = make_arm(gravity=gravity, mass0=0.75, rate=0.0)
    for q, dq, db, ddb, t in random_states(5):
        w_r = arm.geometry.lumped_regressor(q, dq, db, ddb)
        assert w_r.shape == (2, 3)
        lhs = arm.mass_matrix(q, t) @ ddb + arm.coriolis_matrix(q, dq, t) @ db + arm.gravity(q, t)
        np.testing.assert_allclose(w_r @ arm.lumped_theta(t), lhs, rtol=1e-12,
                                   atol=1e-12 * max(1.0, float(np.max(np.abs(lhs)))))


def test_lumped_regressor_misses_the_payload_rate() -> None:
    """With the ramp, eq. (55) leaves out F: the reason Comparison B is not exact here."""
    arm = make_arm()
    q, dq, db, ddb, t = np.array([0.3, 0.7]), np.array([0.5, -0.2]), np.array([0.4, 0.1]), np.zeros(2), 2.0
    lumped = arm.geometry.lumped_regressor(q, dq, db, ddb) @ arm.lumped_theta(t)
    assert np.max(np.abs(property3_lhs(arm, q, dq, db, ddb, t) - lumped)) > 1e-2


@pytest.mark.parametrize("name", sorted(ARMS))
def test_acceleration_solves_eq1(name: str) -> None:
    arm = ARMS[name]
    rng = np.random.default_rng(6)
    for q, dq, _, _, t in random_states(7):
        tau = rng.normal(0.0, 10.0, 2)
        m = arm.mass_matrix(q, t)
        rhs = tau - (arm.coriolis_matrix(q, dq, t) + arm.payload_rate_matrix(q, t)) @ dq - arm.gravity(q, t)
        expected = np.linalg.solve(m, rhs)
        ddq = arm.acceleration(t, q, dq, tau)
        np.testing.assert_allclose(ddq, expected, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(expected)))))
        np.testing.assert_allclose(inverse_dynamics(arm, t, q, dq, ddq), tau, rtol=1e-12, atol=1e-11)


def test_gravity_is_zero_without_g() -> None:
    np.testing.assert_array_equal(make_arm().gravity(np.array([0.3, 0.4]), 1.0), [0.0, 0.0])


def test_eta_of_section_vi() -> None:
    """m_p = 0.3 t, I_p = 0.01 m_p / 2, and their rates."""
    np.testing.assert_allclose(make_arm().eta(2.0), [0.6, 0.003, 0.3, 0.0015], rtol=1e-15, atol=0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"l1_m": 0.0}, r"link lengths must be > 0"),
        ({"l2_m": -1.0}, r"link lengths must be > 0"),
        ({"gravity_mps2": -9.81}, r"gravity_mps2 must be >= 0"),
    ],
)
def test_bad_geometry(kwargs: dict, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        TwoLinkGeometry(**kwargs)


@pytest.mark.parametrize("kwargs", [{"p1": 0.0}, {"p3": -0.1}, {"p2": -0.2}])
def test_bad_constant_parameters(kwargs: dict) -> None:
    with pytest.raises(ModelError, match=r"p1, p3 must be > 0 and p2 >= 0"):
        TwoLinkArm(**kwargs)


@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_a_batch_steps_each_arm_as_one_arm_does(gravity: float) -> None:
    """The batch form of (48) (its time-only terms as 0-d arrays, kept per stage time) gives each
    arm the single arm's numbers exactly, step after step."""
    from etilc_sim.integrate import IntegratorConfig

    arm, config = make_arm(gravity, mass0=0.2), IntegratorConfig(dt_s=1e-3, substeps=2)
    rng = np.random.default_rng(3)
    x, tau = rng.normal(size=(5, 4)), rng.normal(size=(5, 2))
    singles = [row.copy() for row in x]
    for j in range(3):
        x = arm.held_step(config, j * 1e-3, x, tau)
        singles = [arm.held_step(config, j * 1e-3, s, u) for s, u in zip(singles, tau)]
        np.testing.assert_array_equal(x, np.array(singles))


def test_the_kept_payload_terms_stay_bounded() -> None:
    """An arm that runs on (a node's clock) does not grow its per-time cache past its limit."""
    from etilc_sim.two_link import PayloadTerms, payload_terms_48

    arm = make_arm()
    terms = PayloadTerms(arm.dynamics_constants, float)
    terms.LIMIT = 4
    for j in range(10):
        assert terms[j * 1e-3] == payload_terms_48(arm.dynamics_constants, j * 1e-3)
        assert len(terms) <= 4
