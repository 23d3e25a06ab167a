# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: crank-fixed-knob
description: >
  Paper V-B. The knob is fixed to the crank web, so the hand turns with the crank
  (k = 0, d = 1, T_D = (0, -r sin s_D, r cos s_D, 1, 0, 0)). Y_R is (48); Y_A is computed
  as the W-weighted pseudoinverse with W = diag(w_lin I3, alpha^2 I3), which is Y_A(alpha)
  of (49) for w_lin = 1; w_lin = 1, alpha = 0 gives Y_A,1 / r and w_lin = 0, alpha = 1 gives
  Y_A,2. λ_A is then a torque [N·m] for every choice (T_D^T Y_A = 1).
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
  urdf: robots/arm6.urdf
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
  scene:                                  # drawn on /scene: disc, web, knob
    - {shape: cylinder, position: ["-0.03", "y_A", "z_A"], rotation: [{x: "s_D"}, {y: "pi/2"}],
       size: [0.3, 0.3, 0.01], color: [0.55, 0.55, 0.6, 0.5]}
    - {shape: cube, position: ["-0.015", "y_A + 0.5*r*cos(s_D)", "z_A + 0.5*r*sin(s_D)"],
       rotation: [{x: "s_D"}], size: [0.02, 0.12, 0.02], color: [0.3, 0.3, 0.35, 1]}
    - {shape: cylinder, position: [0, "y_A + cos(s_D)*r", "z_A + sin(s_D)*r"],
       rotation: [{y: "pi/2"}], size: [0.025, 0.025, 0.03], color: [0.9, 0.6, 0.1, 1]}
  lagrangian:
    kinetic: "0.5*I_c*s_D_dot^2"
    potential: "g*l_c*m_c*sin(s_D)"
    dissipation: "0.5*D_c*s_D_dot^2"
  weights: {linear: "w_lin", angular: "alpha^2"}
  reaction:                               # Y_R of (48)
    f_b:   [1, 0, 0, 0, 0, 0]
    g_bc:  {direction: [0, "-sin(s_D)", "cos(s_D)", "-r", 0, 0], unit: N}   # a force [N]
    f_c:   [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0:  [0, 0, 0, 0, 1, 0]
    m_z0:  [0, 0, 0, 0, 0, 1]
task:
  rate: 1000
  duration: 3.0
  motion:
    s_D: {waypoints: [0.0, 3.1416], max_velocity: 2.0, max_acceleration: 4.0, max_jerk: 40}
  redundancy: {objective: min_torque}
