<?xml version="1.0"?>
<!--
  A 3-joint series-elastic arm written for the tests (not a real robot): a yaw joint a1 at the
  base, then two pitch joints a2, a3 carrying a 0.4 m and a 0.3 m link. Plain URDF; the SEA
  parameters are in sea3_arm.yaml beside it. It shows that nothing in the controller is tied to
  Baxter's left arm.
-->
<robot name="sea3_arm">
  <link name="base"/>
  <link name="l1">
    <inertial>
      <origin xyz="0.0 0.0 0.05" rpy="0.0 0.0 0.0"/>
      <mass value="2.0"/>
      <inertia ixx="0.004" ixy="0.0" ixz="0.0" iyy="0.004" iyz="0.0" izz="0.003"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.05" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </visual>
  </link>
  <joint name="a1" type="revolute">
    <parent link="base"/>
    <child link="l1"/>
    <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.5" upper="2.5" velocity="2.0" effort="40.0"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="0.2 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <mass value="3.0"/>
      <inertia ixx="0.003" ixy="0.0" ixz="0.0" iyy="0.042" iyz="0.0" izz="0.042"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <geometry><cylinder radius="0.04" length="0.4"/></geometry>
    </visual>
  </link>
  <joint name="a2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-2.5" upper="2.5" velocity="2.0" effort="40.0"/>
  </joint>
  <link name="l3">
    <inertial>
      <origin xyz="0.15 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <mass value="1.5"/>
      <inertia ixx="0.001" ixy="0.0" ixz="0.0" iyy="0.0115" iyz="0.0" izz="0.0115"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <geometry><cylinder radius="0.03" length="0.3"/></geometry>
    </visual>
  </link>
  <joint name="a3" type="revolute">
    <parent link="l2"/>
    <child link="l3"/>
    <origin xyz="0.4 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-2.5" upper="2.5" velocity="2.0" effort="12.0"/>
  </joint>
</robot>
