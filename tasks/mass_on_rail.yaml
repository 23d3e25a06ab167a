# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: mass-on-rail
description: >
  Paper V-C. A disk tool of radius r pushes on the frictionless skewed face (angle beta) of
  a body of mass m on a rail along y0, held by a spring k_E (k = 3: position on the face
  and rotation about its normal; d = 1: the body's position s_D). The tool slides along x
  while it compresses the spring and lets it back. Unilateral contact: (53) and (54).
parameters:
  y_A: 0.40       # face origin at s = 0 [m]
  beta: 0.7853981633974483
  m: 2.0          # body mass [kg]
  k_E: 200.0      # spring stiffness [N/m]
  c_E: 2.0        # rail viscous friction [N·s/m]
  r: 0.03         # tool disk radius [m]
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.02], rpy: [3.141592653589793, 0, 0]}   # C's z = face normal, out of the face
  seed: [1.361, -1.129, 1.963, -3.179, 1.423, 2.992]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic:
    s_K1: {initial: 0.0}     # along x on the face [m]
    s_K2: {initial: 0.25}    # up the face [m]
    s_K3: {initial: 0.0}     # tool rotation about the face normal [rad]
  dynamic:
    s_D: {initial: 0.02}     # body position, 0 at the spring's rest [m]
  pose:                                   # (50), zxz Euler angles (0, beta, s_K3)
    position: ["s_K1", "y_A + s_K2*cos(beta) + s_D", "s_K2*sin(beta)"]
    rotation: [{z: 0}, {x: "beta"}, {z: "s_K3"}]
  scene:                                  # drawn on /scene: the face (beta), the rail
    - {shape: cube, position: ["0", "y_A + s_D + 0.1*cos(beta)", "0.1*sin(beta)"],
       rotation: [{x: "beta"}], size: [0.3, 0.3, 0.01], color: [0.2, 0.5, 0.8, 0.6]}
    - {shape: cube, position: ["0", "y_A", "-0.02"], size: [0.03, 0.6, 0.01],
       color: [0.3, 0.3, 0.3, 1]}
  lagrangian:                             # (55)
    kinetic: "0.5*m*s_D_dot^2"
    potential: "0.5*k_E*s_D^2"
    dissipation: "0.5*c_E*s_D_dot^2"
  reaction:                               # Y_R of (52): moments in the face plane [N·m]
    m_1: [0, 0, 0, 1, 0, 0]
    m_2: [0, 0, 0, 0, "cos(beta)", "sin(beta)"]
  active:                                 # Y_A of (52), corrected: push along -normal [N]
    f_n: [0, "sin(beta)", "-cos(beta)", 0, 0, 0]
task:
  rate: 1000
  motion:
    s_D:  {waypoints: [0.02, 0.08, 0.02], max_velocity: 0.1, max_acceleration: 0.5, max_jerk: 5}
    s_K1: {waypoints: [0.0, 0.10, 0.0], max_velocity: 0.1, max_acceleration: 0.5, max_jerk: 5}
  redundancy: {objective: min_torque}
checks:
  constraints:
    - {name: pushing, expr: "f_n >= 0"}                             # (53)
    - {name: inside_disk, expr: "sqrt(m_1^2 + m_2^2) <= r*f_n"}     # (54)
