<?xml version="1.0"?>
<!-- A drawer in a cabinet: the cabinet is the root (placed by the task), the drawer slides out
     along −x of the cabinet (towards the robot) on a rail with viscous damping 10 N·s/m and
     Coulomb friction 4 N; drawer 3 kg; the handle at the drawer's front. -->
<robot name="drawer">
  <link name="cabinet"/>
  <link name="drawer">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <link name="handle"/>
  <joint name="slide" type="prismatic">
    <parent link="cabinet"/>
    <child link="drawer"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.4" effort="0" velocity="1"/>
    <dynamics damping="10" friction="4"/>
  </joint>
  <joint name="handle_mount" type="fixed">
    <parent link="drawer"/>
    <child link="handle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
