"""ArmSimulation, the initial-state distribution and the disturbance of Remark 5."""

from __future__ import annotations

import numpy as np

from etilc_sim import IntegratorConfig, TwoLinkArm, step_zoh
from etilc_sim.simulation import ArmSimulation, InitialStateDistribution, SinusoidalDisturbance


def test_initial_state_is_a_function_of_seed_and_k() -> None:
    dist = InitialStateDistribution()
    q_a, dq_a = dist.draw(0, 3)
    dist.draw(0, 4)
    q_b, dq_b = dist.draw(0, 3)
    np.testing.assert_array_equal(q_a, q_b)
    np.testing.assert_array_equal(dq_a, dq_b)
    assert not np.array_equal(dist.draw(0, 4)[0], q_a)
    assert not np.array_equal(dist.draw(1, 3)[0], q_a)


def test_initial_state_range_of_section_vi() -> None:
    dist = InitialStateDistribution()
    for k in range(50):
        q0, dq0 = dist.draw(0, k)
        assert np.all(q0 >= [1.0, 0.8]) and np.all(q0 <= [1.1, 0.9])
        assert np.all(dq0 >= 0.0) and np.all(dq0 <= 0.05)


def test_disturbance_is_bounded_and_drawn_per_iteration() -> None:
    dist = SinusoidalDisturbance(amplitude_nm=(0.5, 0.2))
    assert dist.active and not SinusoidalDisturbance().active
    phases = dist.phases(0, 1)
    values = np.array([dist.value(t, phases) for t in np.linspace(0, 5, 501)])
    assert np.all(np.abs(values) <= [0.5, 0.2])
    assert np.max(np.abs(values[:, 0])) > 0.49
    assert not np.array_equal(dist.phases(0, 2), phases)


def test_step_applies_the_disturbance() -> None:
    arm, cfg = TwoLinkArm(), IntegratorConfig(dt_s=1e-3)
    dist = SinusoidalDisturbance(amplitude_nm=(0.5, 0.5))
    sim = ArmSimulation(arm, cfg, dist)
    phases = dist.phases(0, 0)
    sim.reset(np.array([1.0, 0.8]), np.zeros(2), phases)
    tau = np.array([1.0, -1.0])
    sim.step(tau)
    sim.step(tau)
    x = np.array([1.0, 0.8, 0.0, 0.0])
    for j in range(2):
        x = step_zoh(arm, cfg, j * 1e-3, x, tau + dist.value(j * 1e-3, phases))
    np.testing.assert_array_equal(sim.x, x)
    assert sim.tick == 2 and abs(sim.t - 2e-3) < 1e-18
    np.testing.assert_array_equal(sim.q, x[:2])
    np.testing.assert_array_equal(sim.dq, x[2:])
    sim.reset(np.array([0.0, 0.0]), np.zeros(2))
    assert sim.tick == 0 and sim.t == 0.0
