"""The sampled error s_bar = (I + dt/m_lb K)^-1 s of the implicit sampling (etilc_ros.laws.sampling)."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_ros.laws import LawError, SamplingConfig
from etilc_sim import TwoLinkArm


def spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + np.eye(n)


def test_literal_is_the_identity() -> None:
    s = np.array([0.3, -0.2])
    assert SamplingConfig(mode="literal").sampled_error(s, np.eye(2) * 1e6, 1e-3) is s


@pytest.mark.parametrize("n", [2, 3])
def test_implicit_solves_the_backward_euler_system(n: int) -> None:
    rng = np.random.default_rng(n)
    cfg = SamplingConfig(inertia_bound_kgm2=0.1)
    for _ in range(20):
        gain, s = spd(rng, n) * 10.0, rng.normal(size=n)
        expected = np.linalg.solve(np.eye(n) + (1e-3 / 0.1) * gain, s)
        np.testing.assert_allclose(cfg.sampled_error(s, gain.copy(), 1e-3), expected, rtol=1e-12, atol=1e-15)


def test_does_not_modify_the_gain() -> None:
    gain = np.array([[5.0, 1.0], [1.0, 4.0]])
    SamplingConfig().sampled_error(np.array([1.0, 2.0]), gain, 1e-3)
    np.testing.assert_array_equal(gain, [[5.0, 1.0], [1.0, 4.0]])


def test_tends_to_s_as_dt_vanishes() -> None:
    s, gain = np.array([0.3, -0.2]), np.array([[50.0, 10.0], [10.0, 40.0]])
    errors = [np.max(np.abs(SamplingConfig().sampled_error(s, gain, dt) - s)) for dt in (1e-3, 1e-4, 1e-5, 1e-6)]
    assert errors[-1] < 2e-4
    assert all(b < a / 5.0 for a, b in zip(errors, errors[1:]))


def test_sampled_loop_contracts_for_any_gain() -> None:
    """s+ = s - dt M^-1 K s_bar: |s+|_M <= |s|_M for M >= m_lb I, however large K is."""
    arm, dt = TwoLinkArm(), 1e-3
    cfg = SamplingConfig(inertia_bound_kgm2=0.1)
    rng = np.random.default_rng(1)
    for scale in (1.0, 1e2, 1e4, 1e6):
        for _ in range(10):
            m = arm.mass_matrix(rng.uniform(-np.pi, np.pi, 2), rng.uniform(0, 5))
            gain, s = spd(rng, 2) * scale, rng.normal(size=2)
            s_next = s - dt * np.linalg.solve(m, gain @ cfg.sampled_error(s, gain.copy(), dt))
            assert s_next @ m @ s_next <= s @ m @ s * (1 + 1e-12)
    # whereas the literal law, with the same large gain, blows s up
    m, gain, s = arm.mass_matrix(np.zeros(2), 0.0), np.eye(2) * 1e5, np.array([1.0, 0.0])
    s_next = s - dt * np.linalg.solve(m, gain @ s)
    assert s_next @ m @ s_next > 10 * (s @ m @ s)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mode": "explicit"}, r"sampling\.mode must be 'implicit' or 'literal', got 'explicit'"),
        ({"inertia_bound_kgm2": 0.0}, r"sampling\.inertia_bound_kgm2 must be > 0, got 0\.0"),
    ],
)
def test_bad_sampling_config(kwargs: dict, message: str) -> None:
    with pytest.raises(LawError, match=message):
        SamplingConfig(**kwargs)  # type: ignore[arg-type]
