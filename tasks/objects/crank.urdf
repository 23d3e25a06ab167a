<?xml version="1.0"?>
<!-- The crank of the paper's V-A as an articulated object: the axis along x at the root
     link's origin (the task places it at A), the angle measured from y; the web's centre of
     mass at l_c = 0.06 m, mass m_c = 1 kg, inertia about the axis I_c = 0.03 kg·m²
     (ixx = I_c − m_c l_c² about the centre of mass); viscous friction D_c = 0.05 N·m·s/rad;
     the knob (massless) at the pin, r = 0.12 m. -->
<robot name="crank">
  <link name="crank_base"/>
  <link name="web">
    <inertial>
      <origin xyz="0 0.06 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0264" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="knob"/>
  <joint name="crank" type="continuous">
    <parent link="crank_base"/>
    <child link="web"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <dynamics damping="0.05" friction="0"/>
  </joint>
  <joint name="knob_pin" type="fixed">
    <parent link="web"/>
    <child link="knob"/>
    <origin xyz="0 0.12 0" rpy="0 0 0"/>
  </joint>
</robot>
