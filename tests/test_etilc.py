"""The error-tracking law, eqs. (7), (13)-(16), one sample at a time against a hand evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_ros.laws import (
    CosineReference,
    EtilcGains,
    EtilcLaw,
    IterationMemory,
    SamplingConfig,
    TrialGrid,
    desired_error_trajectory,
)
from etilc_sim import TwoLinkGeometry

DT = 1e-3
Q0, DQ0 = np.array([1.05, 0.85]), np.array([0.01, 0.02])
GEOMETRY = TwoLinkGeometry(gravity_mps2=9.81)


def make_law(mode: str, seed: int = 0) -> EtilcLaw:
    law = EtilcLaw(model=GEOMETRY, reference=CosineReference(), grid=TrialGrid(), gains=EtilcGains(
        sampling=SamplingConfig(mode=mode)))  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    signals = {k: rng.normal(0.0, 20.0, v.shape) for k, v in law.memory.signals.items()}  # some beyond eta_bar
    law.load_memory(IterationMemory(law="etilc", n_samples=law.grid.n_samples, signals=signals, iteration=4))
    return law


def by_hand(law: EtilcLaw, t: float, q: np.ndarray, dq: np.ndarray, theta: np.ndarray, j: int):
    """Eqs. (7), (13), (15) written out, with the sampled error of the law's sampling mode."""
    g = law.gains
    qd, dqd, ddqd = law.reference.evaluate(t)
    qd0, dqd0, _ = law.reference.evaluate(0.0)
    e_d, de_d, dde_d = desired_error_trajectory(Q0 - qd0, DQ0 - dqd0, g.t_eps_s).evaluate(t)
    z = (q - qd) - e_d
    dz = (dq - dqd) - de_d
    s = dz + g.lam * z
    phi, w = GEOMETRY.regressors(q, dq, dqd + de_d - g.lam * z, ddqd + dde_d - g.lam * dz)
    if g.sampling.mode == "implicit":
        s = np.linalg.solve(np.eye(2) + DT / g.sampling.inertia_bound_kgm2 * (g.gamma1 * np.eye(2) + g.gamma3 * w @ w.T), s)
    eta_prev = np.clip(law.memory.signals["eta"][j], -g.eta_bar, g.eta_bar)
    eta = eta_prev - g.gamma3 * w.T @ s
    tau = -g.gamma1 * s + phi @ theta + w @ eta
    return tau, eta, phi, s


@pytest.mark.parametrize("mode", ["literal", "implicit"])
def test_one_sample_is_eqs_13_to_15(mode: str) -> None:
    law = make_law(mode)
    law.start_iteration(Q0, DQ0)
    theta0 = law.memory.signals["theta"][-1]  # theta_k(0) = theta_{k-1}(T)
    t, j = 0.3, 300
    q, dq = np.array([0.9, 0.7]), np.array([-0.2, 0.1])
    tau = law.update(t, DT, q, dq)
    expected_tau, expected_eta, _, _ = by_hand(law, t, q, dq, theta0, j)
    np.testing.assert_allclose(tau, expected_tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law._current["eta"][j], expected_eta, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(law._current["theta"][j], theta0)


def test_theta_follows_eq14_over_a_held_sample() -> None:
    """theta after one sample = the ODE (14) integrated with Phi, s held (fine explicit Euler)."""
    law = make_law("literal")
    g = law.gains
    law.start_iteration(Q0, DQ0)
    theta0 = law.memory.signals["theta"][-1].copy()
    t, j = 0.3, 300
    q, dq = np.array([0.9, 0.7]), np.array([-0.2, 0.1])
    law.update(t, DT, q, dq)
    _, _, phi, s = by_hand(law, t, q, dq, theta0, j)
    theta, theta_prev, n = theta0.copy(), law.memory.signals["theta"][j], 20000
    for _ in range(n):
        theta += (DT / n) * (-g.gamma2 * phi.T @ s + g.mu * (theta_prev - theta)) / (1.0 - g.mu)
    # the next sample uses it
    t1, q1, dq1 = t + DT, q + DT * dq, dq
    tau1 = law.update(t1, DT, q1, dq1)
    np.testing.assert_allclose(law._current["theta"][j + 1], theta, rtol=1e-6, atol=1e-9)
    expected_tau1, _, _, _ = by_hand(law, t1, q1, dq1, law._current["theta"][j + 1], j + 1)
    np.testing.assert_allclose(tau1, expected_tau1, rtol=1e-12, atol=1e-12)


def test_first_iteration_starts_from_zero() -> None:
    """theta_{-1} = 0, eta_{-1} = 0: at t = 0, z = dz = 0 and the torque is zero."""
    law = EtilcLaw(model=GEOMETRY, reference=CosineReference(), grid=TrialGrid(), gains=EtilcGains())
    law.start_iteration(Q0, DQ0)
    np.testing.assert_allclose(law.update(0.0, DT, Q0, DQ0), 0.0, rtol=0, atol=1e-14)
    e_d, de_d, _ = law.error_trajectory.evaluate(0.0)
    qd, dqd, _ = law.reference.evaluate(0.0)
    np.testing.assert_allclose(e_d, Q0 - qd, rtol=0, atol=1e-15)
    np.testing.assert_allclose(de_d, DQ0 - dqd, rtol=0, atol=1e-15)


def test_tracking_terms_vanish_on_the_desired_error_trajectory() -> None:
    law = EtilcLaw(model=GEOMETRY, reference=CosineReference(), grid=TrialGrid(), gains=EtilcGains())
    law.start_iteration(Q0, DQ0)
    for t in (0.1, 0.5, 0.6, 2.0):
        qd, dqd, _ = law.reference.evaluate(t)
        e_d, de_d, _ = law.error_trajectory.evaluate(t)
        terms = law.tracking_terms(t, qd + e_d, dqd + de_d)
        np.testing.assert_allclose(terms.s, 0.0, rtol=0, atol=1e-14)


def test_error_trajectory_before_any_iteration() -> None:
    law = EtilcLaw(model=GEOMETRY, reference=CosineReference(), grid=TrialGrid(), gains=EtilcGains())
    with pytest.raises(RuntimeError, match=r"no iteration started"):
        law.error_trajectory  # noqa: B018


def test_tabulated_terms_equal_the_evaluated_ones() -> None:
    """The loop looks q_d and q~d up on the grid (q~d by the grid's quintic basis); the result is
    evaluating them at t, to rounding."""
    law = make_law("implicit")
    law.start_iteration(Q0, DQ0)
    rng = np.random.default_rng(5)
    for j in (0, 1, 250, 599, 600, 3000, 5000):
        q, dq = rng.normal(size=2), rng.normal(size=2)
        looked_up = law._tracking_terms_at(j, q, dq)
        evaluated = law.tracking_terms(j * DT, q, dq)
        for name in ("s", "phi", "w"):
            np.testing.assert_allclose(getattr(looked_up, name), getattr(evaluated, name), rtol=1e-12, atol=1e-12)
