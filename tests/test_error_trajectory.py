"""The desired error trajectory, eqs. (4)-(6), and the quintic blend of the rectified reference (53)."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_ros.laws.error_trajectory import (DesiredErrorTrajectory, QuinticBlend, desired_error_trajectory, quintic_basis,
                                           quintic_blend)
from etilc_ros.laws.errors import LawError

T_EPS = 0.6
E0 = np.array([0.2, 0.3])
DE0 = np.array([0.05, -0.04])


@pytest.fixture
def trajectory() -> DesiredErrorTrajectory:
    return desired_error_trajectory(E0, DE0, T_EPS)


def test_starts_at_the_measured_error(trajectory: DesiredErrorTrajectory) -> None:
    x, dx, ddx = trajectory.evaluate(0.0)
    np.testing.assert_allclose(x, E0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dx, DE0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ddx, [0.0, 0.0], rtol=0, atol=1e-15)  # a2 = 0


def test_coefficients_a0_a1_a2(trajectory: DesiredErrorTrajectory) -> None:
    a = trajectory.blend.coefficients
    assert a.shape == (2, 6)
    np.testing.assert_array_equal(a[:, 0], E0)
    np.testing.assert_array_equal(a[:, 1], DE0)
    np.testing.assert_array_equal(a[:, 2], [0.0, 0.0])


def test_reaches_zero_at_t_eps_from_below(trajectory: DesiredErrorTrajectory) -> None:
    # the polynomial itself at t_eps: value, rate and acceleration all vanish (eq. 6)
    x, dx, ddx = trajectory.blend.evaluate(T_EPS)
    np.testing.assert_allclose(x, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dx, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddx, 0.0, rtol=0, atol=1e-12)
    # and just before t_eps the trajectory is continuous with the zero after it
    x, dx, ddx = trajectory.evaluate(T_EPS - 1e-9)
    np.testing.assert_allclose(x, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dx, 0.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ddx, 0.0, rtol=0, atol=1e-6)


@pytest.mark.parametrize("t", [T_EPS, T_EPS + 1e-3, 1.0, 2.5, 5.0])
def test_identically_zero_after_t_eps(trajectory: DesiredErrorTrajectory, t: float) -> None:
    for part in trajectory.evaluate(t):
        assert part.shape == (2,)
        np.testing.assert_array_equal(part, [0.0, 0.0])


def test_nonzero_before_t_eps(trajectory: DesiredErrorTrajectory) -> None:
    x, _, _ = trajectory.evaluate(0.3)
    assert np.all(np.abs(x) > 1e-3)


def test_derivatives_are_consistent(trajectory: DesiredErrorTrajectory) -> None:
    h = 1e-6
    for t in (0.1, 0.25, 0.45):
        x_p, dx_p, _ = trajectory.evaluate(t + h)
        x_m, dx_m, _ = trajectory.evaluate(t - h)
        _, dx, ddx = trajectory.evaluate(t)
        np.testing.assert_allclose((x_p - x_m) / (2 * h), dx, rtol=0, atol=1e-8)
        np.testing.assert_allclose((dx_p - dx_m) / (2 * h), ddx, rtol=0, atol=1e-7)


def eq6_coefficients(a0: float, a1: float, te: float) -> np.ndarray:
    """[a3, a4, a5] by solving the 3x3 system of eq. (6) (a2 = 0)."""
    a2 = 0.0
    matrix = np.array([[te**3, te**4, te**5], [3 * te**2, 4 * te**3, 5 * te**4], [6 * te, 12 * te**2, 20 * te**3]])
    rhs = np.array([-a0 - a1 * te - a2 * te**2, -a1 - 2 * a2 * te, -2 * a2])
    return np.linalg.solve(matrix, rhs)


@pytest.mark.parametrize("te", [0.1, 0.6, 1.7])
def test_closed_form_equals_eq6_solve(te: float) -> None:
    rng = np.random.default_rng(3)
    e0, de0 = rng.normal(size=2), rng.normal(size=2)
    a = desired_error_trajectory(e0, de0, te).blend.coefficients
    for i in range(2):
        expected = eq6_coefficients(e0[i], de0[i], te)
        np.testing.assert_allclose(a[i, 3:], expected, rtol=1e-10, atol=1e-12 * np.max(np.abs(expected)))


def test_quintic_blend_meets_nonzero_targets() -> None:
    """Eq. (53): from (q_k(0), dq_k(0)) to (q_d, dq_d, ddq_d)(t_eps)."""
    x0, v0 = np.array([1.05, 0.83]), np.array([0.02, 0.04])
    x_end, v_end, a_end = np.array([0.66, 0.36]), np.array([-0.45, -0.63]), np.array([-0.66, -0.87])
    blend = quintic_blend(x0, v0, T_EPS, x_end, v_end, a_end)
    assert isinstance(blend, QuinticBlend)
    x, dx, ddx = blend.evaluate(0.0)
    np.testing.assert_allclose(x, x0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dx, v0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ddx, 0.0, rtol=0, atol=1e-15)
    x, dx, ddx = blend.evaluate(T_EPS)
    np.testing.assert_allclose(x, x_end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dx, v_end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddx, a_end, rtol=0, atol=1e-11)


@pytest.mark.parametrize("te", [0.0, -0.5])
def test_non_positive_t_eps_is_rejected(te: float) -> None:
    with pytest.raises(LawError, match=r"t_eps_s must be > 0"):
        desired_error_trajectory(E0, DE0, te)


def test_sample_is_evaluate_on_a_grid(trajectory: DesiredErrorTrajectory) -> None:
    """The laws tabulate q~d once per iteration; the table holds exactly what evaluate gives."""
    times = np.arange(1001) * 1e-3
    table = trajectory.sample(times)
    assert all(part.shape == (1001, 2) for part in table)
    for j in (0, 1, 299, 599, 600, 601, 1000):
        for row, value in zip(table, trajectory.evaluate(j * 1e-3)):
            np.testing.assert_array_equal(row[j], value)
    for part in table:
        np.testing.assert_array_equal(part[600:], 0.0)
        assert np.all(np.abs(part[1:590]).sum(axis=1) > 0.0)


def test_blend_sample_is_evaluate_on_a_grid() -> None:
    blend = quintic_blend(E0, DE0, T_EPS, np.array([0.5, 0.1]), np.array([-0.4, 0.2]), np.array([0.3, -0.3]))
    times = np.linspace(0.0, 1.0, 17)
    table = blend.sample(times)
    for i, t in enumerate(times):
        for row, value in zip(table, blend.evaluate(float(t))):
            np.testing.assert_array_equal(row[i], value)


def test_coefficients_are_read_only(trajectory: DesiredErrorTrajectory) -> None:
    with pytest.raises(ValueError, match=r"read-only"):
        trajectory.blend.coefficients[0, 0] = 1.0
    zero, _, _ = trajectory.evaluate(1.0)
    with pytest.raises(ValueError, match=r"read-only"):
        zero[0] = 1.0


def test_blend_on_a_grid_basis_is_its_sample() -> None:
    """The products with the grid's basis (what the etilc law uses at sample 0) equal the polynomial."""
    blend = quintic_blend(np.array([0.3, -0.2, 1.1]), np.array([-1.0, 0.5, 0.0]), 0.6,
                          np.array([0.1, 0.0, -0.4]), np.array([0.2, 0.0, 1.0]), np.array([-3.0, 0.0, 2.0]))
    times = np.arange(600) * 1e-3
    for by_basis, by_polynomial in zip(blend.on_basis(quintic_basis(times)), blend.sample(times)):
        assert by_basis.shape == (600, 3)
        np.testing.assert_allclose(by_basis, by_polynomial, rtol=1e-12, atol=1e-12)
    x, dx, ddx = quintic_basis(np.array([2.0]))
    np.testing.assert_array_equal(x, [[1, 2, 4, 8, 16, 32]])
    np.testing.assert_array_equal(dx, [[0, 1, 4, 12, 32, 80]])
    np.testing.assert_array_equal(ddx, [[0, 0, 2, 12, 48, 160]])
