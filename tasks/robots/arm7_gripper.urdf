<?xml version="1.0"?>
<!--
  arm7_gripper: hybridtask's arm7 (tasks/robots/arm7.urdf, unchanged: same links, joints,
  limits, damping) with a two-finger parallel gripper on the flange `tool0` (Panda-hand-like).
  - `hand` (0.73 kg, a 0.06 x 0.20 x 0.07 m box about its centre of mass), fixed to `tool0`.
  - `finger1`, `finger2`: prismatic, 0 to 0.04 m each (the opening is twice that), along +y and
    -y of the hand, at 0.0584 m from the flange; each finger 0.02 kg (a 0.02 x 0.02 x 0.05 m box).
    `finger2` is a <mimic> of `finger1` (multiplier 1, offset 0): one actuator moves both.
  - `tcp`: a fixed frame at the centre between the fingertips, 0.1034 m from the flange,
    oriented as the flange.
  The <visual>/<collision> meshes (package://hybridtask_description/meshes/hand.stl and
  meshes/finger.stl) are references only, not shipped: hybridtask reads the kinematics and
  inertias, never the geometry, so a missing mesh never fails a task.
  Use with robot.locked_joints (docs/task-format.md): hybridtask refuses unlocked mimic joints.
-->
<robot name="arm7_gripper">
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
  <joint name="hand_joint" type="fixed">
    <parent link="tool0"/>
    <child link="hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.73"/>
      <inertia ixx="0.00273" ixy="0" ixz="0" iyy="0.000517" iyz="0" izz="0.00265"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://hybridtask_description/meshes/hand.stl"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://hybridtask_description/meshes/hand.stl"/></geometry>
    </collision>
  </link>
  <joint name="finger1" type="prismatic">
    <parent link="hand"/>
    <child link="finger1_link"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <link name="finger1_link">
    <inertial>
      <origin xyz="0 0.01 0.025" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="4.83e-6" ixy="0" ixz="0" iyy="4.83e-6" iyz="0" izz="1.33e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/finger.stl"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/finger.stl"/></geometry>
    </collision>
  </link>
  <joint name="finger2" type="prismatic">
    <parent link="hand"/>
    <child link="finger2_link"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
    <mimic joint="finger1" multiplier="1" offset="0"/>
  </joint>
  <link name="finger2_link">
    <inertial>
      <origin xyz="0 -0.01 0.025" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="4.83e-6" ixy="0" ixz="0" iyy="4.83e-6" iyz="0" izz="1.33e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
      <geometry><mesh filename="meshes/finger.stl"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
      <geometry><mesh filename="meshes/finger.stl"/></geometry>
    </collision>
  </link>
  <joint name="tcp_joint" type="fixed">
    <parent link="hand"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
  <link name="tcp"/>
</robot>
