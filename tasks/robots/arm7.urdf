<?xml version="1.0"?>
<!--
  arm7: a 7-R collaborative arm, hybridtask's own model (not a vendor file).
  Kinematics are Panda-like (offsets 0.333, 0.316, 0.0825, 0.384, 0.088 m, flange 0.107 m).
  Masses are Panda-like (4.97, 0.647, 3.23, 3.59, 1.23, 1.67, 0.736 kg); inertias are those of
  solid cylinders about each link's centre of mass (approximate, physically valid).
  Limits: Panda position limits, torque 87 x4 / 12 x3 N·m, velocity 2.175 x4 / 2.61 x3 rad/s.
  Joint viscous damping 0.5 (joints 1-4) and 0.2 (joints 5-7) N·m·s/rad.
  Frame `tool0` is the flange. No meshes: the visuals are simple cylinders.
-->
<robot name="arm7">
  <material name="grey"><color rgba="0.7 0.7 0.72 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <link name="link0">
    <inertial>
      <origin xyz="-0.025 0 0.06" rpy="0 0 0"/>
      <mass value="2.92"/>
      <inertia ixx="0.00834633" ixy="0" ixz="0" iyy="0.00834633" iyz="0" izz="0.007154"/>
    </inertial>
    <visual>
      <origin xyz="-0.025 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.14"/></geometry>
      <material name="dark"/>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.003875 0.002081 -0.175" rpy="0 0 0"/>
      <mass value="4.97068"/>
      <inertia ixx="0.0417537" ixy="0" ixz="0" iyy="0.0417537" iyz="0" izz="0.00894723"/>
    </inertial>
    <visual>
      <origin xyz="0.003875 0.002081 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.3"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.00273865" ixy="0" ixz="0" iyy="0.00116447" iyz="0" izz="0.00273865"/>
    </inertial>
    <visual>
      <origin xyz="-0.003141 -0.02872 0.003495" rpy="1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 -0.316 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/>
      <mass value="3.2286"/>
      <inertia ixx="0.0197214" ixy="0" ixz="0" iyy="0.0197214" iyz="0" izz="0.00581149"/>
    </inertial>
    <visual>
      <origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.25"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0825 0 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="-0.05317 0.104419 0.027454" rpy="0 0 0"/>
      <mass value="3.5879"/>
      <inertia ixx="0.0219161" ixy="0" ixz="0" iyy="0.00645821" iyz="0" izz="0.0219161"/>
    </inertial>
    <visual>
      <origin xyz="-0.05317 0.104419 0.027454" rpy="1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.06" length="0.25"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
    <dynamics damping="0.2" friction="0"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/>
      <mass value="1.22595"/>
      <inertia ixx="0.00715135" ixy="0" ixz="0" iyy="0.00715135" iyz="0" izz="0.00153243"/>
    </inertial>
    <visual>
      <origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.25"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
    <dynamics damping="0.2" friction="0"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/>
      <mass value="1.66656"/>
      <inertia ixx="0.00416639" ixy="0" ixz="0" iyy="0.00416639" iyz="0" izz="0.00208319"/>
    </inertial>
    <visual>
      <origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.15"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.088 0 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
    <dynamics damping="0.2" friction="0"/>
  </joint>
  <link name="link7">
    <inertial>
      <origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/>
      <mass value="0.735522"/>
      <inertia ixx="0.00107264" ixy="0" ixz="0" iyy="0.00107264" iyz="0" izz="0.000919402"/>
    </inertial>
    <visual>
      <origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="tool0_fixed_joint" type="fixed">
    <parent link="link7"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
