<?xml version="1.0"?>
<!-- A 3-DOF arm written for this example (not from a package): base yaw, shoulder pitch,
     elbow pitch. Links are aluminium-like tubes; inertias are those of solid cylinders about
     their centres of mass (I = m·(3r² + L²)/12 across, m·r²/2 along). -->
<robot name="three_dof_arm">
  <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="teal"><color rgba="0.1 0.6 0.6 1"/></material>
  <material name="amber"><color rgba="0.95 0.65 0.1 1"/></material>

  <link name="base_link">
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.12" length="0.1"/></geometry>
      <material name="steel"/></visual>
  </link>

  <link name="turret">
    <inertial><origin xyz="0 0 0.1"/><mass value="3.0"/>
      <inertia ixx="0.0130" iyy="0.0130" izz="0.0135" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.095" length="0.2"/></geometry>
      <material name="steel"/></visual>
  </link>
  <joint name="base_yaw" type="revolute">
    <parent link="base_link"/><child link="turret"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="150" velocity="2.5"/>
  </joint>

  <link name="upper_arm">
    <inertial><origin xyz="0.3 0 0"/><mass value="4.0"/>
      <inertia ixx="0.0032" iyy="0.1216" izz="0.1216" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.3 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.04" length="0.6"/></geometry>
      <material name="teal"/></visual>
  </link>
  <joint name="shoulder_pitch" type="revolute">
    <parent link="turret"/><child link="upper_arm"/><origin xyz="0 0 0.2"/><axis xyz="0 -1 0"/>
    <limit lower="-1.8" upper="1.8" effort="200" velocity="2.0"/>
  </joint>

  <link name="forearm">
    <inertial><origin xyz="0.25 0 0"/><mass value="2.0"/>
      <inertia ixx="0.0009" iyy="0.0421" izz="0.0421" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.25 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.5"/></geometry>
      <material name="amber"/></visual>
  </link>
  <joint name="elbow_pitch" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/><origin xyz="0.6 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="2.5" effort="100" velocity="2.5"/>
  </joint>

  <link name="tool"/>
  <joint name="tool_joint" type="fixed"><parent link="forearm"/><child link="tool"/><origin xyz="0.5 0 0"/></joint>
</robot>
