# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: crank-gripper-arm7
description: >
  crank_free_knob_arm7 with a gripper: the 7-R arm with a two-finger hand (arm7_gripper.urdf)
  holds the crank's knob between its fingers, closed at 0.02 m each and locked (the second
  finger is a <mimic> of the first). The contact frame C is at the fingertip centre `tcp`.
  A quarter turn and back over 3 s, motion mode (39); the seventh joint's self-motion is
  resolved by the null-space posture objective.
parameters:
  r: 0.12       # crank web length [m]
  y_A: 0.45     # crank axis position [m]
  z_A: 0.35
  I_c: 0.03     # crank inertia about its axis [kg·m²]
  m_c: 1.0      # crank mass [kg]
  l_c: 0.06     # distance of the centre of mass from the axis [m]
  D_c: 0.05     # viscous friction at the axis [N·m·s/rad]
  g: 9.81
robot:
  urdf: robots/arm7_gripper.urdf
  locked_joints: {finger1: 0.02, finger2: 0.02}   # fingers closed on the knob [m]
  frame: tcp
  tool: {rpy: [0, -1.5707963267948966, 0]}   # C's x axis = flange axis, at the fingertips
  seed: [1.981, 0.401, -0.017, -1.866, -1.306, 1.276, -0.837]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic:
    s_K: {initial: 0.0}
  dynamic:
    s_D: {initial: 0.0}
  pose:                                   # (42)
    position: ["0", "y_A + r*cos(s_D)", "z_A + r*sin(s_D)"]
    rotation: [{x: "s_K"}]
  scene:                                  # drawn on /scene: disc, web, knob
    - {shape: cylinder, position: ["-0.03", "y_A", "z_A"], rotation: [{x: "s_D"}, {y: "pi/2"}],
       size: [0.3, 0.3, 0.01], color: [0.55, 0.55, 0.6, 0.5]}
    - {shape: cube, position: ["-0.015", "y_A + 0.5*r*cos(s_D)", "z_A + 0.5*r*sin(s_D)"],
       rotation: [{x: "s_D"}], size: [0.02, 0.12, 0.02], color: [0.3, 0.3, 0.35, 1]}
    - {shape: cylinder, position: [0, "y_A + cos(s_D)*r", "z_A + sin(s_D)*r"],
       rotation: [{y: "pi/2"}], size: [0.025, 0.025, 0.03], color: [0.9, 0.6, 0.1, 1]}
  lagrangian:                             # (45), with the typo g I_c m_c -> g l_c m_c
    kinetic: "0.5*I_c*s_D_dot^2"
    potential: "g*l_c*m_c*sin(s_D)"
    dissipation: "0.5*D_c*s_D_dot^2"
  reaction:                               # Y_R of (44)
    f_b:  [1, 0, 0, 0, 0, 0]
    f_c:  [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0: [0, 0, 0, 0, 1, 0]
    m_z0: [0, 0, 0, 0, 0, 1]
  active:                                 # Y_A of (44): λ_A is the tangential force [N]
    f_t:  [0, "-sin(s_D)", "cos(s_D)", 0, 0, 0]
task:
  rate: 1000
  duration: 3.0
  motion:
    s_D: {waypoints: [0.0, "pi/2", 0.0], max_velocity: 2.0, max_acceleration: 4.0, max_jerk: 40}
  redundancy: {objective: posture, kp: 25, kd: 10}   # null-space posture: no self-motion drift
checks:
  torque_limits: true
