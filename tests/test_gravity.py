"""Arms with gravity: a driver that compensates the arm's own weight (arm.gravity_compensated,
plant.gravity_compensated), theta starting from the URDF (theta0), the idle hold (arm.idle) and
abort.max_tau_nm from the effort limits; offline, in the batch and in the controller's core."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from etilc_ros.batch import BatchExperiment
from etilc_ros.config import initial_theta, load_config, make_law
from etilc_ros.control.controller import ControllerCore, IterationFailed
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.params import MAX_TAU_PER_LIMIT, ConfigError
from etilc_sim.chain_dynamics import gravity_torques

CONFIG = Path(__file__).resolve().parents[1] / "config"
PANDA = CONFIG / "panda.yaml"
PAPER = CONFIG / "paper.yaml"
SHORT = {"trial.period_s": 1.0, "trial.t_eps_s": 0.6, "trial.dt_s": 0.004}
COMPENSATED = {"/**": {**SHORT, "arm.gravity_compensated": True}, "etilc_sim": {"plant.gravity_compensated": True}}
EXTERNAL = {"arm.driver": "external", "arm.reset": "trigger", "arm.reset_service": "/mock_arm/home",
            "command.stamped": False, "command.topic": "/effort_controller/commands"}
RNG = np.random.default_rng(19)


def panda(overrides: dict | None = None, shared: dict | None = None):  # type: ignore[no-untyped-def]
    over: dict = {"/**": {**SHORT, **(shared or {})}}
    for section, values in (overrides or {}).items():
        over.setdefault(section, {}).update(values)
    return load_config([PANDA], over)


def js(config, iterations: int) -> list[float]:  # type: ignore[no-untyped-def]
    return [r.j for r in OfflineExperiment(config).run(iterations)]


# -- the URDF's gravity torque ---------------------------------------------------------------
def test_the_nominal_gravity_is_pinocchios_on_the_urdf_and_the_chains_links_alone() -> None:
    shared = panda().shared
    gravity = shared.nominal_gravity()
    assert gravity is not None
    urdf = pin.buildModelFromUrdf(str(Path(__file__).resolve().parents[1] / "etilc_sim" / "data" / "panda.urdf"))
    data = urdf.createData()
    chain = shared.chain
    assert chain is not None
    for _ in range(5):
        q = RNG.uniform(-1.5, 1.5, 7)
        want = pin.computeGeneralizedGravity(urdf, data, q)
        np.testing.assert_allclose(gravity.torque(q), want, rtol=0, atol=1e-9)
        links_and_no_payload = np.vstack((chain.link_parameters(), np.zeros(10)))
        np.testing.assert_allclose(gravity_torques(chain.kinematics, chain.create_data(), q, links_and_no_payload,
                                                   np.array([0.0, 0.0, -9.81])), want, rtol=0, atol=1e-9)
    assert float(np.max(np.abs(want))) > 1.0  # a torque that matters: the test could fail
    assert load_config([PAPER]).shared.nominal_gravity() is None  # the paper's arm: no URDF, no gravity


# -- a compensating driver -----------------------------------------------------------------
def test_a_compensating_driver_with_a_controller_that_subtracts_it_learns_as_the_plain_arm() -> None:
    plain, compensated = js(panda(), 3), js(panda(COMPENSATED), 3)
    # the driver adds G(q) continuously, the controller subtracts it at the sample (held): 2 % apart at 250 Hz
    assert compensated == pytest.approx(plain, rel=0.05)
    assert compensated[2] < compensated[0] / 2


def test_a_compensating_driver_unknown_to_the_controller_gets_the_weight_twice() -> None:
    driver_only = panda({"etilc_sim": {"plant.gravity_compensated": True}})
    j = js(driver_only, 1)
    assert j[0] > 2.0 * js(panda(), 1)[0]  # the law's gravity and the driver's: the arm is pushed up by G(q)


def test_the_command_is_the_laws_torque_minus_the_urdfs_gravity() -> None:
    config = panda(COMPENSATED)
    plain = ControllerCore(panda().shared, make_law(panda().controller, panda().shared))
    core = ControllerCore(config.shared, make_law(config.controller, config.shared))
    q0, dq0 = config.sim.initial_state.draw(0, 0)
    for c in (plain, core):
        c.prepare()
        c.start(0, q0, dq0)
    want = np.array(plain.sample(0, q0, dq0))
    got = np.array(core.sample(0, q0, dq0))
    gravity = config.shared.nominal_gravity().torque(q0)  # type: ignore[union-attr]
    np.testing.assert_allclose(core.tau, want, rtol=0, atol=1e-12)  # the law's torque is the same
    np.testing.assert_allclose(got, want - gravity, rtol=0, atol=1e-12)


def test_the_batch_is_the_single_run_with_a_compensating_driver_and_theta0() -> None:
    for theta0 in ("model", "zero"):
        cs = [panda({**COMPENSATED, "etilc_controller": {"theta0": theta0, "gains.gamma3": g}})
              for g in (2.0, 4.0)]
        batch = BatchExperiment(cs, [0, 1])
        rows = [batch.run_iteration() for _ in range(2)]
        for i, (c, seed) in enumerate(zip(cs, [0, 1])):
            single = OfflineExperiment(c, seed=seed).run(2)
            for k, r in enumerate(single):
                assert rows[k].j[i] == pytest.approx(r.j, rel=1e-9, abs=1e-12), (theta0, i, k)
                assert rows[k].max_abs_tau[i] == pytest.approx(r.max_abs_tau, rel=1e-9), (theta0, i, k)



# -- theta0 ---------------------------------------------------------------------------------
def test_theta0_model_starts_from_the_urdfs_parameters_and_lowers_j0() -> None:
    model, zero = panda(), panda({"etilc_controller": {"theta0": "zero"}})
    assert (model.controller.theta0, zero.controller.theta0) == ("model", "zero")
    law = make_law(model.controller, model.shared)
    chain = model.shared.chain
    assert chain is not None
    theta0 = initial_theta(model.controller, model.shared)
    assert theta0 is not None
    np.testing.assert_array_equal(theta0[:70], chain.link_parameters().ravel())
    np.testing.assert_array_equal(theta0[70:], np.zeros(7))  # the armature: not in a URDF
    assert np.all(law.memory.signals["theta"] == theta0)
    assert not np.any(make_law(zero.controller, zero.shared).memory.signals["theta"])
    j_model, j_zero = js(model, 1)[0], js(zero, 1)[0]
    assert j_model < j_zero / 2, (j_model, j_zero)


def test_the_papers_arm_starts_from_zero_and_keeps_its_figures() -> None:
    config = load_config([PAPER])
    assert config.controller.theta0 == "zero"
    assert OfflineExperiment(config).run_iteration().j == pytest.approx(0.07454147370538328, rel=1e-12)


# -- the idle hold and the homing PD ----------------------------------------------------------
def test_idle_defaults_follow_the_driver_and_gravity() -> None:
    assert panda().shared.arm.idle == "zero"  # the simulator holds its arm between iterations
    assert panda(shared=EXTERNAL).shared.arm.idle == "hold"  # an external arm that falls under zero effort
    assert panda(shared={**EXTERNAL, "arm.gravity_compensated": True}).shared.arm.idle == "zero"
    assert panda(shared={**EXTERNAL, "robot.gravity_mps2": 0.0}).shared.arm.idle == "zero"
    assert panda(shared={**EXTERNAL, "arm.idle": "zero"}).shared.arm.idle == "zero"


def test_hold_is_the_urdfs_gravity_minus_damping_after_an_iteration_and_on_abort() -> None:
    config = panda(shared={**EXTERNAL, "trial.period_s": 0.1, "trial.t_eps_s": 0.05})
    core = ControllerCore(config.shared, make_law(config.controller, config.shared))
    gravity = config.shared.nominal_gravity()
    assert gravity is not None
    q, dq = np.array([0.4, 0.0, 0.4, -1.7, 0.5, 2.1, 1.3]), np.full(7, 0.1)
    want = np.clip(gravity.torque(q) - config.shared.arm.hold_kd * dq, -87.0, 87.0)
    np.testing.assert_allclose(core.idle_command(q, dq), want, rtol=0, atol=1e-12)
    assert abs(want[1]) > 5.0  # joint 2 carries the arm: a hold that could be told from zero
    core.prepare()
    core.start(0, q, dq)
    for j in range(core.n_ticks + 1):
        command = core.sample(j, q, dq)
    assert core.finished
    np.testing.assert_allclose(command, want, rtol=0, atol=1e-12)  # sample N: the hold, not zero
    np.testing.assert_allclose(core.abort(), want, rtol=0, atol=1e-12)


def test_homing_adds_the_urdfs_gravity_to_the_pd() -> None:
    over = {**EXTERNAL, "arm.reset": "homing", "arm.home_q_rad": [0.4, 0.0, 0.4, -1.7, 0.5, 2.1, 1.3]}
    for compensated in (False, True):
        config = panda(shared={**over, "arm.gravity_compensated": compensated})
        core = ControllerCore(config.shared, make_law(config.controller, config.shared))
        core.arm()
        q = np.array([0.45, 0.05, 0.4, -1.7, 0.5, 2.1, 1.3])
        pd = np.clip(-100.0 * (q - np.array(over["arm.home_q_rad"])), -20.0, 20.0)
        got = np.array(core.home(1, q, np.zeros(7)))
        extra = 0.0 if compensated else config.shared.nominal_gravity().torque(q)  # type: ignore[union-attr]
        np.testing.assert_allclose(got, np.clip(pd + extra, -87.0, 87.0) if not compensated else pd, rtol=0, atol=1e-9)


# -- abort.max_tau_nm ---------------------------------------------------------------------------
def test_abort_max_tau_defaults_to_a_multiple_of_the_effort_limits() -> None:
    assert panda().shared.abort_tau_nm == MAX_TAU_PER_LIMIT * 87.0
    assert load_config([]).shared.abort_tau_nm == MAX_TAU_PER_LIMIT * 80.0  # the paper's arm, nothing set
    assert load_config([PAPER]).shared.abort_tau_nm == 1.0e4  # config/paper.yaml keeps its bound: as set
    config = panda()
    core = ControllerCore(config.shared, make_law(config.controller, config.shared))
    core.prepare()
    q0, dq0 = config.sim.initial_state.draw(0, 0)
    core.start(0, q0, dq0)
    with pytest.raises(IterationFailed, match=r"exceeds abort.max_tau_nm = 870$"):
        core.sample(0, q0, dq0 + 1e4)  # a state no arm reaches: the law's torque past 870 N m


# -- validation -------------------------------------------------------------------------------
@pytest.mark.parametrize(("config", "over", "message"), [
    (PAPER, {"/**": {"arm.gravity_compensated": True}}, r"arm.gravity_compensated: true needs robot.model: urdf"),
    (PANDA, {"/**": {"arm.gravity_compensated": True, "robot.gravity_mps2": 0.0}},
     r"arm.gravity_compensated: true needs .* robot.gravity_mps2 > 0"),
    (PAPER, {"etilc_sim": {"plant.gravity_compensated": True}}, r"plant.gravity_compensated: true needs robot.model: urdf"),
    (PAPER, {"etilc_controller": {"theta0": "model"}}, r"theta0: model .* needs robot.model: urdf"),
    (PANDA, {"etilc_controller": {"theta0": "urdf"}}, r"theta0 must be one of 'auto', 'zero', 'model'"),
    (PANDA, {"/**": {"arm.idle": "brake"}}, r"arm.idle must be one of 'auto', 'zero', 'hold'"),
    (PANDA, {"/**": {"arm.idle": "hold"}}, r"arm.idle: hold needs arm.driver: external"),
    (PAPER, {"/**": {**EXTERNAL, "arm.idle": "hold"}}, r"arm.idle: hold .* needs robot.model: urdf"),
    (PANDA, {"/**": {"arm.gravity_compensated": "yes"}}, r"arm.gravity_compensated must be true or false"),
    (PANDA, {"/**": {"abort.max_tau_nm": -1.0}}, r"abort.max_tau_nm must be in \[0, inf\)"),
    (PANDA, {"/**": {"arm.hold.kd": -1.0}}, r"arm.hold.kd must be in \[0, inf\)"),
])
def test_the_new_keys_are_validated_naming_key_and_allowed_values(config: Path, over: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config([config], over)


def test_a_clip_with_a_compensating_driver_is_reported_as_the_single_run_reports_it() -> None:
    """Effort limits of 0.5 N m: the command (the law's torque less G(q)) is clipped in iteration 0; the
    batch names the same sample, joint and values as the single run."""
    config = panda({**COMPENSATED, "/**": {**COMPENSATED["/**"], "limits.effort_nm": [0.5] * 7, "abort.max_tau_nm": 1.0e4}})
    single = OfflineExperiment(config, seed=0).run_iteration()
    batch = BatchExperiment([config], [0]).run_iteration()
    assert single.reason and "clipped" in single.reason
    assert batch.reason[0] == single.reason
