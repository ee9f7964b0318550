<?xml version="1.0"?>
<!-- The two-link arm of section VI as a URDF, for tests: l1 = 1 m, l2 = 0.6 m, joint axes z, the arm in
     the x-y plane. Masses and inertias chosen so that the lumped parameters of eq. (48) are the paper's
     p1 = 3.4, p2 = 0.2, p3 = 0.15 kg m^2, and gravity along -y gives the point-mass G of two_link.py:
       p3 = I2 + m2 c2^2 = 0.11 + 1.0 * 0.2^2,            p2 = m2 l1 c2 = 1.0 * 1.0 * 0.2,
       p1 - p3 = I1 + m1 c1^2 + m2 l1^2 = 1.125 + 4.5 * 0.25 + 1.0,  (p1 - p3) / l1 = m1 c1 + m2 l1 = 3.25.
     The tip link sits at the end of link 2, where the payload is. -->
<robot name="paper_two_link">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="4.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="1.125" iyz="0" izz="1.125"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.11" iyz="0" izz="0.11"/>
    </inertial>
  </link>
  <link name="tip"/>
  <joint name="joint1" type="continuous">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="joint2" type="continuous">
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <parent link="link1"/>
    <child link="link2"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
    <parent link="link2"/>
    <child link="tip"/>
  </joint>
</robot>
