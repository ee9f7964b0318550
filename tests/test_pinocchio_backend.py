"""The Pinocchio backend (the run-time default of a serial chain) against the numpy derivation:
the plant's forward dynamics and the controller's regressors, to round-off, for the Panda and an
oblique 3-joint arm, with a payload ramp, armature and gravity."""

from __future__ import annotations

import numpy as np
import pytest
from chain_fixtures import panda_chain, three_joint_chain

from etilc_sim import PayloadProfile
from etilc_sim.errors import ModelError
from etilc_sim.serial_arm import ChainPayload, ChainRegressorModel, SerialChainArm

CHAINS = {"panda": panda_chain(), "three_joint": three_joint_chain()}
PAYLOADS = {"ramp": PayloadProfile(mass0_kg=0.2, rate_kgps=0.3, radius_m=0.1),
            "constant": PayloadProfile(mass0_kg=0.75, rate_kgps=0.0, radius_m=0.05)}


def arms(chain, profile, backend):  # type: ignore[no-untyped-def]
    return SerialChainArm(chain, ChainPayload(profile, com_m=(0.01, -0.02, 0.03)), limit_effort=False,
                          armature_kgm2=np.linspace(0.05, 0.2, chain.n_joints), backend=backend)


@pytest.mark.parametrize("payload", sorted(PAYLOADS))
@pytest.mark.parametrize("name", sorted(CHAINS))
def test_aba_equals_the_checked_forward_dynamics(name: str, payload: str) -> None:
    chain = CHAINS[name]
    fast, checked = arms(chain, PAYLOADS[payload], "pinocchio"), arms(chain, PAYLOADS[payload], "numpy")
    rng = np.random.default_rng(7)
    n = chain.n_joints
    for _ in range(20):
        q, dq, tau, t = rng.uniform(-2.5, 2.5, n), rng.normal(0.0, 1.5, n), rng.normal(0.0, 20.0, n), rng.uniform(0, 5)
        want = checked.acceleration(t, q, dq, tau)
        np.testing.assert_allclose(fast.acceleration(t, q, dq, tau), want, rtol=1e-10, atol=1e-10 * np.abs(want).max())


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_the_regressors_equal_the_numpy_derivation(name: str) -> None:
    chain = CHAINS[name]
    gravity = (0.0, 0.0, -9.81)
    fast = ChainRegressorModel(chain.kinematics, gravity, backend="pinocchio")
    checked = ChainRegressorModel(chain.kinematics, gravity, backend="numpy")
    rng = np.random.default_rng(8)
    n = chain.n_joints
    for _ in range(20):
        q, dq, db, ddb = rng.uniform(-2.5, 2.5, n), rng.normal(0, 1.5, n), rng.normal(0, 1.5, n), rng.normal(0, 3, n)
        want = checked.stacked_regressor(q, dq, db, ddb)
        got = fast.stacked_regressor(q, dq, db, ddb)
        assert got.shape == want.shape == (n, 11 * n + 20)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * max(1.0, np.abs(want).max()))
        for a, b in zip(fast.regressors(q, dq, db, ddb), checked.regressors(q, dq, db, ddb)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * max(1.0, np.abs(want).max()))


def test_property3_holds_with_the_fast_regressors() -> None:
    """Phi theta + W eta = M ddb + C db + F (db/2 + dq/2) + G, the plant's M, C, F, G."""
    chain = CHAINS["panda"]
    arm = arms(chain, PAYLOADS["ramp"], "pinocchio")
    rng = np.random.default_rng(9)
    n = chain.n_joints
    for _ in range(10):
        q, dq, db, ddb, t = rng.uniform(-2, 2, n), rng.normal(0, 1, n), rng.normal(0, 1, n), rng.normal(0, 2, n), 2.5
        phi, w = arm.regressors(q, dq, db, ddb)
        want = (arm.mass_matrix(q, t) @ ddb + arm.coriolis_matrix(q, dq, t) @ db
                + arm.payload_rate_matrix(q, t) @ (0.5 * db + 0.5 * dq) + arm.gravity(q, t))
        np.testing.assert_allclose(phi @ arm.theta + w @ arm.eta(t), want, rtol=0, atol=1e-10 * np.abs(want).max())


def test_a_non_physical_payload_is_still_refused_by_the_checked_path() -> None:
    arm = SerialChainArm(three_joint_chain(), ChainPayload(PayloadProfile(mass0_kg=0.0, rate_kgps=-50.0)))
    assert arm.backend == "pinocchio"
    with pytest.raises(ModelError, match="not positive definite"):
        arm.acceleration(5.0, np.zeros(3), np.zeros(3), np.zeros(3))


def test_an_unknown_backend_is_refused() -> None:
    with pytest.raises(ModelError, match="backend must be one of pinocchio, numpy"):
        ChainRegressorModel(three_joint_chain().kinematics, backend="mujoco")


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_a_batch_is_each_arm_exactly(name: str) -> None:
    """A batch `(B, n)` runs Pinocchio arm by arm and the rest on the whole batch: each row is the
    one-arm result to the bit (ABA and the stacked regressor)."""
    chain = CHAINS[name]
    arm = arms(chain, PAYLOADS["ramp"], "pinocchio")
    rng = np.random.default_rng(9)
    q, dq, db, ddb, tau = (rng.normal(0.0, 1.5, (5, chain.n_joints)) for _ in range(5))
    np.testing.assert_array_equal(arm.acceleration(0.3, q, dq, tau),
                                  np.array([arm.acceleration(0.3, *row) for row in zip(q, dq, tau)]))
    np.testing.assert_array_equal(arm.stacked_regressor(q, dq, db, ddb),
                                  np.array([arm.stacked_regressor(*row) for row in zip(q, dq, db, ddb)]))


def test_a_copied_arm_runs_its_batch_with_its_own_payload() -> None:
    """A batch runs on Pinocchio's model pools (made at the first batch): a copy or a pickle of the
    arm makes its own, and its rows are still the one-arm results at any t."""
    import copy
    import pickle

    arm = arms(CHAINS["panda"], PAYLOADS["ramp"], "pinocchio")
    rng = np.random.default_rng(11)
    q, dq, tau = (rng.normal(0.0, 1.0, (3, 7)) for _ in range(3))
    arm.acceleration(0.3, q, dq, tau)  # the pools exist before the copy
    for other in (copy.copy(arm), copy.deepcopy(arm), pickle.loads(pickle.dumps(arm))):
        for t in (0.3, 2.5):
            np.testing.assert_array_equal(other.acceleration(t, q, dq, tau),
                                          np.array([arm.acceleration(t, *row) for row in zip(q, dq, tau)]))
