# yaml-language-server: $schema=../../../schemas/task.schema.json
hybridtask: 1
name: crank-fixed-knob-short
description: >
  tests/test_simulate.py: tasks/crank_fixed_knob.yaml (paper V-B) with a short profile, the
  crank turning by 1 rad (about 1.1 s) in a 1.2 s task at 200 Hz. Same parameters, robot and environment.
parameters:
  r: 0.12
  y_A: 0.45
  z_A: 0.35
  I_c: 0.03
  m_c: 1.0
  l_c: 0.06
  D_c: 0.05
  g: 9.81
  w_lin: 1.0    # linear weight of W
  alpha: 0.05   # length [m]: angular weight alpha^2
robot:
  urdf: ../../../tasks/robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, -1.5707963267948966, 0]}
  seed: [-1.155, -2.148, -1.499, 0.506, 0.416, -1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic: {}
  dynamic:
    s_D: {initial: 0.0}
  pose:                                   # (47)
    position: ["0", "y_A + r*cos(s_D)", "z_A + r*sin(s_D)"]
    rotation: [{x: "s_D"}]
  lagrangian:
    kinetic: "0.5*I_c*s_D_dot^2"
    potential: "g*l_c*m_c*sin(s_D)"
    dissipation: "0.5*D_c*s_D_dot^2"
  weights: {linear: "w_lin", angular: "alpha^2"}
  reaction:                               # Y_R of (48)
    f_b:   [1, 0, 0, 0, 0, 0]
    g_bc:  {direction: [0, "-sin(s_D)", "cos(s_D)", "-r", 0, 0], unit: N}
    f_c:   [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0:  [0, 0, 0, 0, 1, 0]
    m_z0:  [0, 0, 0, 0, 0, 1]
task:
  rate: 200
  duration: 1.2
  motion:
    s_D: {waypoints: [0.0, 1.0], max_velocity: 2.0, max_acceleration: 4.0, max_jerk: 40}
  redundancy: {objective: min_torque}
