"""Parsing a URDF into a SerialChain: what is read, and a one-line error for each bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from chain_fixtures import PANDA_URDF, THREE_JOINT_URDF, panda_chain, three_joint_chain

from etilc_sim.chain import parameters_from_com
from etilc_sim.errors import ModelError
from etilc_sim.urdf import UrdfError, chain_from_urdf_file, chain_from_urdf_text

PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))


def test_the_panda_chain_reads_joints_limits_and_inertials() -> None:
    chain = panda_chain()
    assert chain.joint_names == PANDA_JOINTS
    assert chain.robot_name == "panda" and chain.source == str(PANDA_URDF)
    assert [lim.effort_nm for lim in chain.limits] == [87.0] * 4 + [12.0] * 3
    assert (chain.limits[3].lower_rad, chain.limits[3].upper_rad) == (-3.0718, -0.0698)
    assert chain.limits[6].velocity_radps == 2.61
    # link1: mass 2.7907 kg, com (0.00033, -0.02204, -0.04762) m, Izz about the com 0.00500443991 kg m^2
    body = chain.bodies[0]
    assert body.mass_kg == 2.7907
    np.testing.assert_allclose(body.com_m, [0.00033, -0.02204, -0.04762], rtol=1e-15)
    assert body.inertia_com_kgm2[2, 2] == pytest.approx(0.00500443991, abs=1e-15)
    # joint2's frame: rpy (-pi/2, 0, 0) at the origin of link1; the flange 0.107 m along link7's z
    np.testing.assert_allclose(chain.kinematics.joints[1].origin[:3, :3], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(chain.kinematics.tip_origin[:3, 3], [0.0, 0.0, 0.107])
    assert chain.locked_joints == ()


def test_robot_description_text_gives_the_same_chain_as_the_file() -> None:
    from_file = panda_chain()
    from_text = chain_from_urdf_text(PANDA_URDF.read_text(), "panda_link0", "panda_link8", PANDA_JOINTS)
    assert from_text.source == "robot_description"
    np.testing.assert_array_equal(from_text.link_parameters(), from_file.link_parameters())
    np.testing.assert_array_equal(from_text.kinematics.origins, from_file.kinematics.origins)


def test_a_shorter_chain_ends_at_any_link_and_carries_what_hangs_below_it() -> None:
    """panda_link4 as tip: four joints; links 5..8 are beyond the tip, off the chain, merged with joints locked."""
    chain = chain_from_urdf_file(PANDA_URDF, "panda_link0", "panda_link4")
    assert chain.joint_names == PANDA_JOINTS[:4]
    assert chain.locked_joints == PANDA_JOINTS[4:]
    assert chain.bodies[3].mass_kg == pytest.approx(2.2037 + 2.2855 + 1.353 + 0.35973)


def test_fixed_links_merge_into_the_body_they_hang_from() -> None:
    chain = three_joint_chain()
    assert chain.joint_names == ("shoulder", "elbow", "wrist_roll")
    assert chain.bodies[1].mass_kg == pytest.approx(1.7 + 0.6)
    wrist = chain.limits[2]
    assert (wrist.lower_rad, wrist.upper_rad, wrist.effort_nm) == (-math.inf, math.inf, 10.0)
    np.testing.assert_allclose(np.linalg.norm(chain.kinematics.axes, axis=1), 1.0)


def test_parameters_are_pinocchio_ordered_about_the_frame_origin() -> None:
    # a 2 kg point at (0, 0, 0.5): I_xx = I_yy = 2 * 0.25 about the origin, I_zz = 0
    pi = parameters_from_com(2.0, np.array([0.0, 0.0, 0.5]), np.zeros((3, 3)))
    np.testing.assert_allclose(pi, [2.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.5, 0.0, 0.0, 0.0])


def replace(old: str, new: str) -> str:
    assert old in THREE_JOINT_URDF
    return THREE_JOINT_URDF.replace(old, new)


BAD = {
    "not xml": ("<robot><link name='a'>", "three_joint: not a valid URDF"),
    "not a robot": ("<sdf version='1.6'/>", "root element <sdf>, expected <robot>"),
    "prismatic on the chain": (replace('name="elbow" type="revolute"', 'name="elbow" type="prismatic"'),
                               "joint 'elbow' on the chain from 'base' to 'tool' is prismatic"),
    "missing inertial": (replace('<link name="fore">\n    <inertial>', '<link name="fore">\n    <inertial_removed>')
                         .replace('izz="0.019"/>\n    </inertial>', 'izz="0.019"/>\n    </inertial_removed>'),
                         "link 'fore' (moved by joint 'elbow') has no <inertial>"),
    "revolute without limit": (replace('<limit lower="-2.0" upper="2.0" velocity="3.0" effort="40"/>', ""),
                               "joint 'elbow' is revolute but has no <limit>"),
    "bad number": (replace('<mass value="1.7"/>', '<mass value="heavy"/>'), "link 'fore' <inertial> <mass> value"),
    "negative mass": (replace('<mass value="1.7"/>', '<mass value="-1.7"/>'), "mass must be >= 0, got -1.7"),
    "unknown joint type": (replace('type="continuous"', 'type="ball"'), "joint 'wrist_roll' has unknown type 'ball'"),
    "undefined link": (replace('<child link="wrist"/>', '<child link="hand"/>'), "child link 'hand' is not defined"),
    "zero axis": (replace('<axis xyz="0 1 1"/>', '<axis xyz="0 0 0"/>'), "joint 'elbow' has a zero <axis>"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdf_is_one_line_error_naming_source_and_element(case: str) -> None:
    text, message = BAD[case]
    with pytest.raises(UrdfError, match=message.replace("(", r"\(").replace(")", r"\)")) as info:
        chain_from_urdf_text(text, "base", "tool", source="three_joint")
    assert "\n" not in str(info.value) and str(info.value).startswith("three_joint")
    assert isinstance(info.value, ModelError)


def test_a_chain_that_does_not_reach_the_tip() -> None:
    with pytest.raises(UrdfError, match="chain from base link 'upper' does not reach tip link 'base'"):
        chain_from_urdf_text(THREE_JOINT_URDF, "upper", "base", source="three_joint")


@pytest.mark.parametrize(("base", "tip", "message"), [
    ("base", "gripper", "tip link 'gripper' is not in the URDF"),
    ("world", "tool", "base link 'world' is not in the URDF"),
])
def test_unknown_base_or_tip_link(base: str, tip: str, message: str) -> None:
    with pytest.raises(UrdfError, match=message):
        chain_from_urdf_text(THREE_JOINT_URDF, base, tip, source="three_joint")


@pytest.mark.parametrize(("names", "message"), [
    (("shoulder", "elbow", "wrist_pitch"), "joint 'wrist_pitch' of joint_names is not in the URDF"),
    (("shoulder", "elbow", "tool_mount"), "joint 'tool_mount' of joint_names is not a moving joint of the chain"),
    (("elbow", "shoulder", "wrist_roll"), r"joint_names must be the chain's moving joints .* in order"),
    (("shoulder", "elbow"), r"in order, \['shoulder', 'elbow', 'wrist_roll'\], got \['shoulder', 'elbow'\]"),
])
def test_joint_names_are_checked_against_the_chain(names: tuple[str, ...], message: str) -> None:
    with pytest.raises(UrdfError, match=message):
        chain_from_urdf_text(THREE_JOINT_URDF, "base", "tool", names, source="three_joint")


def test_an_unreadable_file_names_it(tmp_path) -> None:
    path = tmp_path / "absent.urdf"
    with pytest.raises(UrdfError, match=f"cannot read URDF {path}"):
        chain_from_urdf_file(path, "base", "tool")
