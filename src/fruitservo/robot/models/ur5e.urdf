<?xml version="1.0"?>
<!-- UR5e, written for fruitservo from Universal Robots' published standard DH parameters
     (UR's published DH table): joint i+1 sits at Tz(d_i) Tx(a_i) Rx(alpha_i) from joint i, so these frames
     are the DH frames. Masses are UR's; inertias and geometry are our approximations. -->
<robot name="ur5e">
  <material name="ur_blue"><color rgba="0.45 0.62 0.80 1"/></material>
  <material name="ur_grey"><color rgba="0.75 0.75 0.75 1"/></material>

  <link name="base_link">
    <inertial><origin xyz="0 0 0.05"/><mass value="4.0"/><inertia ixx="0.0044" iyy="0.0044" izz="0.0072" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.045"/><geometry><cylinder radius="0.075" length="0.09"/></geometry><material name="ur_grey"/></visual>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.1416" effort="150"/>
  </joint>
  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0.12"/><mass value="3.761"/><inertia ixx="0.0103" iyy="0.0103" izz="0.0067" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.12"/><geometry><cylinder radius="0.06" length="0.09"/></geometry><material name="ur_blue"/></visual>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.1416" effort="150"/>
  </joint>
  <link name="upper_arm_link">
    <inertial><origin xyz="-0.2125 0 0.138"/><mass value="8.058"/><inertia ixx="0.015" iyy="0.134" izz="0.134" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="-0.2125 0 0.138" rpy="0 1.5708 0"/><geometry><cylinder radius="0.054" length="0.425"/></geometry><material name="ur_grey"/></visual>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.1416" effort="150"/>
  </joint>
  <link name="forearm_link">
    <inertial><origin xyz="-0.1961 0 0.007"/><mass value="2.846"/><inertia ixx="0.004" iyy="0.031" izz="0.031" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="-0.1961 0 0.007" rpy="0 1.5708 0"/><geometry><cylinder radius="0.04" length="0.392"/></geometry><material name="ur_grey"/></visual>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.1416" effort="28"/>
  </joint>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 0 0.1"/><mass value="1.37"/><inertia ixx="0.002" iyy="0.002" izz="0.0015" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.038" length="0.08"/></geometry><material name="ur_blue"/></visual>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.1416" effort="28"/>
  </joint>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0.08"/><mass value="1.3"/><inertia ixx="0.002" iyy="0.002" izz="0.0015" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.08"/><geometry><cylinder radius="0.038" length="0.07"/></geometry><material name="ur_blue"/></visual>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.0997" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.1416" effort="28"/>
  </joint>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0 0.08"/><mass value="0.365"/><inertia ixx="0.0002" iyy="0.0002" izz="0.0003" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.085"/><geometry><cylinder radius="0.032" length="0.03"/></geometry><material name="ur_grey"/></visual>
  </link>

  <joint name="flange_fixed" type="fixed">
    <parent link="wrist_3_link"/><child link="flange"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>
</robot>
