"""URDF fixtures of the serial-chain tests: the shipped Panda, a skewed 3-joint arm, the paper's arm."""

from __future__ import annotations

from pathlib import Path

from etilc_sim.urdf import chain_from_urdf_file, chain_from_urdf_text

DATA = Path(__file__).resolve().parent / "data"
PANDA_URDF = Path(__file__).resolve().parents[1] / "etilc_sim" / "data" / "panda.urdf"
TWO_LINK_URDF = DATA / "paper_two_link.urdf"

# Three revolute joints with oblique axes, rotated origins, off-diagonal inertias, a fixed link with
# mass between joints 2 and 3 (merged into body 2), a continuous joint, and a tool frame at the tip.
THREE_JOINT_URDF = """<?xml version="1.0"?>
<robot name="three_joint">
  <link name="base"/>
  <link name="upper">
    <inertial>
      <origin xyz="0.02 -0.01 0.15" rpy="0.1 -0.2 0.3"/>
      <mass value="3.2"/>
      <inertia ixx="0.031" ixy="0.002" ixz="-0.001" iyy="0.027" iyz="0.003" izz="0.011"/>
    </inertial>
  </link>
  <link name="fore">
    <inertial>
      <origin xyz="0.18 0.01 -0.02" rpy="0 0.4 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.004" ixy="-0.0005" ixz="0.0002" iyy="0.021" iyz="0.0001" izz="0.019"/>
    </inertial>
  </link>
  <link name="elbow_housing">
    <inertial>
      <origin xyz="0.05 0 0.01" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0009" iyz="0" izz="0.0007"/>
    </inertial>
  </link>
  <link name="wrist">
    <inertial>
      <origin xyz="0 0.01 0.04" rpy="0.3 0 -0.1"/>
      <mass value="0.8"/>
      <inertia ixx="0.0012" ixy="0.0001" ixz="0" iyy="0.0011" iyz="-0.0002" izz="0.0006"/>
    </inertial>
  </link>
  <link name="tool"/>
  <joint name="shoulder" type="revolute">
    <origin xyz="0.01 0.02 0.3" rpy="0.05 0 0.2"/>
    <parent link="base"/>
    <child link="upper"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" velocity="3.0" effort="60"/>
  </joint>
  <joint name="elbow" type="revolute">
    <origin xyz="0 0.05 0.3" rpy="-1.2 0.1 0"/>
    <parent link="upper"/>
    <child link="fore"/>
    <axis xyz="0 1 1"/>
    <limit lower="-2.0" upper="2.0" velocity="3.0" effort="40"/>
  </joint>
  <joint name="housing_mount" type="fixed">
    <origin xyz="0.25 0 0" rpy="0 0 0.5"/>
    <parent link="fore"/>
    <child link="elbow_housing"/>
  </joint>
  <joint name="wrist_roll" type="continuous">
    <origin xyz="0.1 0 0.02" rpy="0 1.0 0"/>
    <parent link="elbow_housing"/>
    <child link="wrist"/>
    <axis xyz="1 0.2 0"/>
    <limit velocity="5.0" effort="10"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <origin xyz="0 0 0.08" rpy="0.2 0 0"/>
    <parent link="wrist"/>
    <child link="tool"/>
  </joint>
</robot>
"""


def panda_chain():
    return chain_from_urdf_file(PANDA_URDF, "panda_link0", "panda_link8")


def three_joint_chain():
    return chain_from_urdf_text(THREE_JOINT_URDF, "base", "tool", source="three_joint")


def two_link_chain():
    return chain_from_urdf_file(TWO_LINK_URDF, "base", "tip")
