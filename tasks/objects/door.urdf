<?xml version="1.0"?>
<!-- A cabinet door with a lever handle (d = 2: hinge and handle) and a latch bolt.
     The frame (root) holds the vertical hinge (z) at its origin; the leaf, 6 kg, 0.02 × 0.5 ×
     0.8 m, extends along +y. The handle's hub is 0.05 m in front of the leaf (−x) at 0.48 m
     from the hinge, turning about the leaf's normal (x); its lever, 0.2 kg, points back towards
     the hinge, the grip 0.08 m from the hub. The latch bolt slides along +y out of the leaf's
     edge (a prismatic joint the tasks lock). -->
<robot name="door">
  <link name="door_frame"/>
  <link name="leaf">
    <inertial>
      <origin xyz="0 0.25 0" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.445" ixy="0" ixz="0" iyy="0.3202" iyz="0" izz="0.1252"/>
    </inertial>
  </link>
  <link name="lever">
    <inertial>
      <origin xyz="0 -0.03 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.00005" iyz="0" izz="0.0002"/>
    </inertial>
  </link>
  <link name="handle_grip"/>
  <link name="bolt">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000001" iyz="0" izz="0.000001"/>
    </inertial>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="door_frame"/>
    <child link="leaf"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="1.8" effort="0" velocity="2"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <joint name="handle" type="revolute">
    <parent link="leaf"/>
    <child link="lever"/>
    <origin xyz="-0.05 0.48 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="0.1" effort="0" velocity="4"/>
    <dynamics damping="0.02" friction="0"/>
  </joint>
  <joint name="grip" type="fixed">
    <parent link="lever"/>
    <child link="handle_grip"/>
    <origin xyz="0 -0.08 0" rpy="0 0 0"/>
  </joint>
  <joint name="latch" type="prismatic">
    <parent link="leaf"/>
    <child link="bolt"/>
    <origin xyz="0 0.5 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.015" effort="0" velocity="0.1"/>
  </joint>
</robot>
