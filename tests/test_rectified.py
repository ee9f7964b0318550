"""Comparison B, eqs. (51)-(55): the rectified reference and one sample of the law."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_ros.laws import CosineReference, IterationMemory, LawError, RectifiedGains, RectifiedLaw, SamplingConfig, TrialGrid
from etilc_sim import TwoLinkGeometry

DT = 1e-3
Q0, DQ0 = np.array([1.05, 0.85]), np.array([0.01, 0.02])
GEOMETRY = TwoLinkGeometry()


def make_law(reference_velocity: str = "literal", mode: str = "implicit") -> RectifiedLaw:
    gains = RectifiedGains(reference_velocity=reference_velocity, sampling=SamplingConfig(mode=mode))  # type: ignore[arg-type]
    return RectifiedLaw(model=GEOMETRY, reference=CosineReference(), grid=TrialGrid(), gains=gains)


def test_rectified_reference_53_54() -> None:
    law = make_law()
    law.start_iteration(Q0, DQ0)
    qr, dqr, ddqr = law.rectified_reference(0.0)
    np.testing.assert_allclose(qr, Q0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dqr, DQ0, rtol=0, atol=1e-15)
    # continuous with q_d at t_eps, up to the acceleration
    assert law._blend is not None
    before = law._blend.evaluate(0.6)  # the quintic's end
    after = law.rectified_reference(0.6)
    for a, b, tol in zip(before, after, (1e-12, 1e-12, 1e-11)):
        np.testing.assert_allclose(a, b, rtol=0, atol=tol)
    for t in (0.6, 1.0, 5.0):
        for a, b in zip(law.rectified_reference(t), CosineReference().evaluate(t)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("reference_velocity", ["literal", "filtered"])
@pytest.mark.parametrize("mode", ["literal", "implicit"])
def test_one_sample_is_eqs_51_52(reference_velocity: str, mode: str) -> None:
    law = make_law(reference_velocity, mode)
    g = law.gains
    previous = np.random.default_rng(1).normal(0.0, 20.0, (5001, 3))
    law.load_memory(IterationMemory(law="rectified", n_samples=5001, signals={"theta": previous}, iteration=2))
    law.start_iteration(Q0, DQ0)
    t, j, q, dq = 0.3, 300, np.array([0.9, 0.7]), np.array([-0.2, 0.1])
    tau = law.update(t, DT, q, dq)
    qr, dqr, ddqr = law.rectified_reference(t)
    e, de = q - qr, dq - dqr
    s_r = de + g.lam * e
    if reference_velocity == "filtered":
        dqr, ddqr = dqr - g.lam * e, ddqr - g.lam * de
        np.testing.assert_allclose(dq - dqr, s_r, rtol=1e-14, atol=1e-15)
    w_r = GEOMETRY.lumped_regressor(q, dq, dqr, ddqr)
    if mode == "implicit":
        s_r = np.linalg.solve(np.eye(2) + DT / 0.1 * (g.gamma4 * np.eye(2) + g.gamma5 * w_r @ w_r.T), s_r)
    theta = np.clip(previous[j], -g.theta_bar, g.theta_bar) - g.gamma5 * w_r.T @ s_r
    np.testing.assert_allclose(tau, -g.gamma4 * s_r + w_r @ theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law._current["theta"][j], theta, rtol=1e-12, atol=1e-12)


def test_bad_reference_velocity() -> None:
    with pytest.raises(LawError, match=r"rectified\.reference_velocity must be 'literal' or 'filtered', got 'slotine'"):
        RectifiedGains(reference_velocity="slotine")


def test_reference_before_any_iteration() -> None:
    with pytest.raises(RuntimeError, match=r"no iteration started"):
        make_law().rectified_reference(0.1)


def test_tabulated_reference_equals_the_evaluated_one() -> None:
    law = make_law()
    law.start_iteration(Q0, DQ0)
    table = law._rectified_on_grid
    for j in (0, 1, 599, 600, 601, 5000):
        for row, value in zip(table, law.rectified_reference(j * DT)):
            np.testing.assert_array_equal(row[j], value)
