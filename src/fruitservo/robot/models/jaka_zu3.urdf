<?xml version="1.0"?>
<!-- JAKA Zu 3, written for fruitservo from the joint table of JAKA's public robot description
     (JAKA's published DH table). Joint origins, axes, limits and link masses are JAKA's; inertias and the
     cylinder geometry are our approximations (for rendering and clearance, not dynamics).
     Frames: base_link (the robot base) ... flange (tool flange, z = approach axis). -->
<robot name="jaka_zu3">
  <material name="jaka_white"><color rgba="0.92 0.92 0.90 1"/></material>
  <material name="jaka_grey"><color rgba="0.35 0.37 0.40 1"/></material>

  <link name="base_link"/>
  <joint name="base_fixed" type="fixed">
    <parent link="base_link"/><child link="link0"/>
    <origin xyz="-0.002 0 -0.00001" rpy="0 0 0"/>
  </joint>
  <link name="link0">
    <inertial><origin xyz="0 0 0.05"/><mass value="3.64"/><inertia ixx="0.012" iyy="0.012" izz="0.010" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.055"/><geometry><cylinder radius="0.065" length="0.11"/></geometry><material name="jaka_grey"/></visual>
    <collision><origin xyz="0 0 0.055"/><geometry><cylinder radius="0.065" length="0.11"/></geometry></collision>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="link0"/><child link="link1"/>
    <origin xyz="0 0 0.15055" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.14" effort="60"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0 0 -0.02"/><mass value="7.04"/><inertia ixx="0.025" iyy="0.025" izz="0.018" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 -0.02"/><geometry><cylinder radius="0.06" length="0.08"/></geometry><material name="jaka_white"/></visual>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.06" length="0.13"/></geometry><material name="jaka_white"/></visual>
    <collision><origin xyz="0 0 -0.02"/><geometry><cylinder radius="0.06" length="0.08"/></geometry></collision>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.48" upper="4.62" velocity="3.14" effort="60"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0.124 0 0.06"/><mass value="18.25"/><inertia ixx="0.04" iyy="0.12" izz="0.12" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.124 0 0.065" rpy="0 1.5708 0"/><geometry><cylinder radius="0.045" length="0.248"/></geometry><material name="jaka_white"/></visual>
    <visual><origin xyz="0.248 0 0.03"/><geometry><cylinder radius="0.05" length="0.12"/></geometry><material name="jaka_white"/></visual>
    <collision><origin xyz="0.124 0 0.065" rpy="0 1.5708 0"/><geometry><cylinder radius="0.045" length="0.248"/></geometry></collision>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.248 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" velocity="3.14" effort="30"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="0.114 0 -0.06"/><mass value="9.52"/><inertia ixx="0.02" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.114 0 -0.03" rpy="0 1.5708 0"/><geometry><cylinder radius="0.037" length="0.228"/></geometry><material name="jaka_white"/></visual>
    <visual><origin xyz="0.228 0 -0.075"/><geometry><cylinder radius="0.04" length="0.09"/></geometry><material name="jaka_white"/></visual>
    <collision><origin xyz="0.114 0 -0.03" rpy="0 1.5708 0"/><geometry><cylinder radius="0.037" length="0.228"/></geometry></collision>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.228 0.0000119 -0.115" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.48" upper="4.62" velocity="3.84" effort="12"/>
  </joint>
  <link name="link4">
    <inertial><origin xyz="0 -0.05 0"/><mass value="3.87"/><inertia ixx="0.006" iyy="0.004" izz="0.006" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 -0.06 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.036" length="0.10"/></geometry><material name="jaka_white"/></visual>
    <collision><origin xyz="0 -0.06 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.036" length="0.10"/></geometry></collision>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 -0.1175 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.84" effort="12"/>
  </joint>
  <link name="link5">
    <inertial><origin xyz="0 0.05 0"/><mass value="4.32"/><inertia ixx="0.006" iyy="0.004" izz="0.006" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0.05 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.036" length="0.09"/></geometry><material name="jaka_white"/></visual>
    <collision><origin xyz="0 0.05 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.036" length="0.09"/></geometry></collision>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0.1065 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.84" effort="12"/>
  </joint>
  <link name="link6">
    <inertial><origin xyz="0 0 -0.01"/><mass value="0.79"/><inertia ixx="0.0008" iyy="0.0008" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.032" length="0.02"/></geometry><material name="jaka_grey"/></visual>
  </link>

  <joint name="flange_fixed" type="fixed">
    <parent link="link6"/><child link="flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>
</robot>
