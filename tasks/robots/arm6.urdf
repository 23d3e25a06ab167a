<?xml version="1.0"?>
<!--
  arm6: a 6-R industrial arm, hybridtask's own model (not a vendor file).
  Kinematics are UR5-like: d1 = 0.0892, a2 = 0.425, a3 = 0.392, d4 = 0.1093, d5 = 0.09475, d6 = 0.0825 [m]
  (shoulder, elbow and wrist-1 axes parallel; the lateral offsets 0.1358, -0.1197, 0.0932 sum to d4).
  Link masses are UR5-like (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879 kg); inertias are those of solid
  cylinders along each link about its centre of mass (positive definite, triangle inequality holds).
  Limits: torque 150/150/150/28/28/28 N·m, velocity 3.15 rad/s, position ±2π rad (revolute, so nq = nv).
  Joint viscous damping 0.5 N·m·s/rad. Frame `tool0` is the flange (z out of the flange).
  No meshes: the visuals are simple cylinders. At q = 0 the arm is stretched along +x.
-->
<robot name="arm6">
  <material name="grey"><color rgba="0.7 0.7 0.72 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.006825" ixy="0" ixz="0" iyy="0.006825" iyz="0" izz="0.01125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.06"/></geometry>
      <material name="dark"/>
    </visual>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.0892" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.7"/>
      <inertia ixx="0.0102675" ixy="0" ixz="0" iyy="0.0102675" iyz="0" izz="0.00666"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.1358 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0.2125 0 0" rpy="0 0 0"/>
      <mass value="8.393"/>
      <inertia ixx="0.0151074" ixy="0" ixz="0" iyy="0.133886" iyz="0" izz="0.133886"/>
    </inertial>
    <visual>
      <origin xyz="0.2125 0 0" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.06" length="0.425"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.425 -0.1197 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <origin xyz="0.196 0 0" rpy="0 0 0"/>
      <mass value="2.275"/>
      <inertia ixx="0.00230344" ixy="0" ixz="0" iyy="0.0302839" iyz="0" izz="0.0302839"/>
    </inertial>
    <visual>
      <origin xyz="0.196 0 0" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.045" length="0.392"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0.392 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.15"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0.0466 0" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.0019504" ixy="0" ixz="0" iyy="0.0009752" iyz="0" izz="0.0019504"/>
    </inertial>
    <visual>
      <origin xyz="0 0.0466 0" rpy="1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.04" length="0.12"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0.0932 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.15"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 -0.047375" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.0019504" ixy="0" ixz="0" iyy="0.0019504" iyz="0" izz="0.0009752"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.047375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.12"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 -0.09475" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.15"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0.07 0" rpy="0 0 0"/>
      <mass value="0.1879"/>
      <inertia ixx="7.58451e-05" ixy="0" ixz="0" iyy="0.000132117" iyz="0" izz="7.58451e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0.07 0" rpy="1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.025"/></geometry>
      <material name="dark"/>
    </visual>
  </link>
  <joint name="tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0.0825 0" rpy="-1.570796326794897 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
