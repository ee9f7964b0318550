"""The RK4 zero-order-hold integrator against an independent high-accuracy solver."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from etilc_sim import IntegratorConfig, PayloadProfile, TwoLinkArm, TwoLinkGeometry, step_zoh
from etilc_sim.errors import ModelError
from etilc_sim.integrate import held_step_arrays

DT = 1e-3
N_STEPS = 400
X0 = np.array([1.0, 0.8, 0.3, -0.2])


def held_torque(j: int) -> np.ndarray:
    """A torque that changes from sample to sample and is held within one."""
    return np.array([20.0 * np.sin(3.0 * j * DT) + 5.0, 5.0 * np.cos(2.0 * j * DT)])


ARMS = {
    "paper": TwoLinkArm(),
    "gravity": TwoLinkArm(geometry=TwoLinkGeometry(gravity_mps2=9.81)),
    "constant payload": TwoLinkArm(payload=PayloadProfile(mass0_kg=0.75, rate_kgps=0.0)),
}


def reference_solution(arm: TwoLinkArm, t0: float = 0.0) -> np.ndarray:
    """DOP853 over each sample separately, the torque constant on it."""
    x = X0.copy()
    out = [x]
    for j in range(N_STEPS):
        tau = held_torque(j)

        def rhs(t: float, y: np.ndarray, tau: np.ndarray = tau) -> np.ndarray:
            return np.concatenate([y[2:], arm.acceleration(t, y[:2], y[2:], tau)])

        t = t0 + j * DT
        sol = solve_ivp(rhs, (t, t + DT), x, method="DOP853", rtol=1e-10, atol=1e-12)
        assert sol.success
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def rk4_solution(arm: TwoLinkArm, substeps: int, t0: float = 0.0) -> np.ndarray:
    config = IntegratorConfig(dt_s=DT, substeps=substeps)
    x = X0.copy()
    out = [x]
    for j in range(N_STEPS):
        x = step_zoh(arm, config, t0 + j * DT, x, held_torque(j))
        out.append(x)
    return np.array(out)


@pytest.fixture(scope="module", params=sorted(ARMS))
def case(request: pytest.FixtureRequest) -> tuple[TwoLinkArm, np.ndarray]:
    arm = ARMS[request.param]
    return arm, reference_solution(arm, t0=0.5)


def test_rk4_agrees_with_dop853(case: tuple[TwoLinkArm, np.ndarray]) -> None:
    arm, reference = case
    assert np.max(np.abs(reference)) > 1.0  # the motion is not trivial
    error1 = np.max(np.abs(rk4_solution(arm, 1, t0=0.5) - reference))
    error4 = np.max(np.abs(rk4_solution(arm, 4, t0=0.5) - reference))
    assert error1 < 1e-9
    assert error4 < 1e-11
    # fourth order: four sub-steps are ~4^4 = 256 times closer (the reference has ~1e-13 error itself)
    assert error4 < error1 / 50.0


def test_step_does_not_modify_its_input() -> None:
    x = X0.copy()
    new = step_zoh(TwoLinkArm(), IntegratorConfig(dt_s=DT), 0.0, x, np.array([1.0, 2.0]))
    np.testing.assert_array_equal(x, X0)
    assert not np.array_equal(new, X0)


def test_the_array_path_and_a_batch_match_the_float_path() -> None:
    """The two-link arm's RK4 on floats (its joint pairs as complex numbers), the same RK4 on arrays
    through `acceleration`, and a batch of three arms: the same numbers."""
    arm = TwoLinkArm(geometry=TwoLinkGeometry(gravity_mps2=9.81))
    config = IntegratorConfig(dt_s=DT, substeps=2)
    x_fast, x_generic = X0.copy(), X0.copy()
    batch = np.stack([X0, X0 + 0.1, X0])
    for j in range(50):
        x_fast = step_zoh(arm, config, j * DT, x_fast, held_torque(j))
        x_generic = held_step_arrays(arm, config, j * DT, x_generic, held_torque(j))
        batch = step_zoh(arm, config, j * DT, batch, np.stack([held_torque(j)] * 3))
    np.testing.assert_array_equal(x_fast, x_generic)
    np.testing.assert_array_equal(batch[0], x_fast)
    np.testing.assert_array_equal(batch[2], x_fast)
    assert not np.array_equal(batch[1], x_fast)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt_s": 0.0}, r"dt_s must be > 0, got 0.0"),
        ({"dt_s": -1e-3}, r"dt_s must be > 0"),
        ({"substeps": 0}, r"substeps must be >= 1, got 0"),
    ],
)
def test_bad_integrator_config(kwargs: dict, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        IntegratorConfig(**kwargs)
