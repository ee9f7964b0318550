"""config/panda.yaml: a 7-joint arm from its URDF through the configuration, the law and the offline loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import CosineReference, EtilcLaw
from etilc_ros.params import ConfigError
from etilc_sim.model import RobotModel
from etilc_sim.serial_arm import ChainRegressorModel, SerialChainArm

REPO = Path(__file__).resolve().parents[1]
PANDA = REPO / "config" / "panda.yaml"
PANDA_URDF = REPO / "etilc_sim" / "data" / "panda.urdf"


def overlay(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "overlay.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def section(name: str, body: str) -> str:
    indented = "\n".join("    " + line for line in body.strip("\n").splitlines())
    return f"{name}:\n  ros__parameters:\n{indented}\n"


def test_panda_config_builds_a_7_joint_arm_and_a_controller_that_knows_kinematics_only() -> None:
    config = load_config([PANDA])
    shared = config.shared
    assert shared.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert isinstance(shared.geometry, ChainRegressorModel)
    np.testing.assert_array_equal(shared.geometry.gravity, [0.0, 0.0, -9.81])
    arm = config.sim.arm
    assert isinstance(arm, SerialChainArm) and isinstance(arm, RobotModel)
    assert (arm.n_joints, arm.n_theta, arm.n_eta) == (7, 77, 20)
    np.testing.assert_array_equal(arm.armature_kgm2, [0.1] * 7)
    assert arm.payload.profile.rate_kgps == 0.3 and arm.payload.com_m == (0.0, 0.0, 0.05)
    assert [lim.effort_nm for lim in shared.joint_limits] == [87.0] * 4 + [12.0] * 3
    qd, _, _ = shared.reference.evaluate(0.0)
    np.testing.assert_allclose(qd, [0.4, 0.0, 0.4, -1.7, 0.5, 2.1, 1.3])
    np.testing.assert_allclose(config.sim.initial_state.q_base_rad, qd)  # q_k(0) drawn from q_d(0) on


def test_the_robot_description_text_serves_as_well_as_the_file(tmp_path: Path) -> None:
    text = PANDA_URDF.read_text().replace('"', "'")
    body = "robot:\n  urdf_path: ''\n  description: \"" + " ".join(text.split()) + "\""
    config = load_config([PANDA, overlay(tmp_path, section("/**", body))])
    assert config.sim.arm.chain.source == "robot_description"
    np.testing.assert_array_equal(config.sim.arm.theta, load_config([PANDA]).sim.arm.theta)


@pytest.mark.parametrize(("text", "message"), [
    (section("/**", "reference:\n  offset_rad: [0.0, 0.0]"),
     r"/\*\*: reference\.offset_rad must have 7 elements \(one per joint\), got 2"),
    (section("etilc_sim", "plant:\n  armature_kgm2: [0.1]"),
     r"etilc_sim: plant\.armature_kgm2 must have 7 elements \(one per joint\), got 1"),
    (section("etilc_sim", "payload:\n  com_m: [0.0, 0.0]"), r"etilc_sim: payload\.com_m must have 3 elements, got 2"),
    (section("/**", "reference:\n  offset_rad: [0.0, -0.3, 0.0, -0.1, 0.0, 1.8, 0.8]"),
     r"the reference of joint panda_joint4 spans \[-0\.4, 0\.2\] rad, outside its limits \[-3\.0718, -0\.0698\]"),
    (section("/**", "reference:\n  angular_rate_radps: [6.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]"),
     r"the reference of joint panda_joint1 reaches 2\.4 rad/s, above its velocity limit 2\.175"),
    (section("etilc_sim", "initial_state:\n  q_base_rad: [0.4, 0.0, 0.4, -1.7, 0.5, 3.7, 1.3]"),
     r"etilc_sim: initial positions of joint panda_joint6 span \[3\.7, 3\.8\] rad, outside its limits"),
    (section("/**", "joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, "
             "panda_finger_joint1]"), r"joint 'panda_finger_joint1' of joint_names is not in the URDF"),
    (section("/**", "robot:\n  tip_link: panda_hand"), r"tip link 'panda_hand' is not in the URDF"),
    (section("/**", "robot:\n  base_link: ''"), r"/\*\*: robot\.model urdf needs robot\.base_link"),
    (section("/**", "robot:\n  urdf_path: package://franka_description/robots/panda.urdf"),
     r"cannot resolve package://franka_description/robots/panda\.urdf: offline, only package://etilc_sim/"),
    (section("/**", "robot:\n  urdf_path: missing/panda.urdf"), r"cannot read URDF missing/panda\.urdf"),
    (section("etilc_controller", "law: rectified"), r"law rectified needs the lumped regressor \(55\) of robot.model two_link"),
])
def test_bad_panda_configs_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        config = load_config([PANDA, overlay(tmp_path, text)])
        from etilc_ros.config import make_law

        make_law(config.controller, config.shared)
    assert "\n" not in str(info.value)


def test_reference_offsets() -> None:
    ref = CosineReference(amplitude_rad=(0.3, 0.5), angular_rate_radps=(1.0, 2.0), offset_rad=(-2.0, 0.0))
    q, dq, ddq = ref.evaluate(0.7)
    np.testing.assert_allclose(q, [-2.0 + 0.3 * np.cos(0.7), 0.5 * np.cos(1.4)])
    np.testing.assert_allclose(dq, [-0.3 * np.sin(0.7), -1.0 * np.sin(1.4)])
    np.testing.assert_allclose(ddq, [-0.3 * np.cos(0.7), -2.0 * np.cos(1.4)])
    grid_q, _, _ = ref.sample(np.array([0.0, 0.7]))
    np.testing.assert_allclose(grid_q[1], q)
    np.testing.assert_allclose(ref.position(0.7), q)


def test_the_panda_learns_within_three_iterations() -> None:
    """J_0 -> J_2 falls below J_0 / 3 (`etilc offline --config config/panda.yaml` runs the 20)."""
    experiment = OfflineExperiment(load_config([PANDA]))
    assert isinstance(experiment.law, EtilcLaw)
    results = [experiment.run_iteration(keep_trace=(k == 2)) for k in range(3)]
    j = [r.j for r in results]
    assert j[2] < j[0] / 3.0, j
    trace = results[2].trace
    assert trace is not None and trace.q.shape == (5001, 7)
    assert results[2].max_abs_tau < 87.0  # within the effort limits of joints 1-4
