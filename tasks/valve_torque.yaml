# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: valve-torque
description: >
  Bolt fastening / valve turning (paper V-A's "desired torque M"): a balanced handwheel with
  a free knob, driven in force mode (33) with λ_A = M/r, M ramping to 0.6 N·m against heavy
  viscous friction. The wheel's angle follows from (35).
parameters:
  r: 0.10
  y_A: 0.45
  z_A: 0.35
  I_c: 0.02
  D_c: 1.0        # heavy friction [N·m·s/rad]
  M: 0.6          # desired torque on the wheel [N·m]
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, -1.5707963267948966, 0]}
  seed: [-1.14, -2.108, -1.567, 0.533, 0.431, -1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic:
    s_K: {initial: 0.0}
  dynamic:
    s_D: {initial: 0.0}
  pose:
    position: ["0", "y_A + r*cos(s_D)", "z_A + r*sin(s_D)"]
    rotation: [{x: "s_K"}]
  scene:                                  # drawn on /scene: rim, two spokes, knob
    - {shape: cylinder, position: ["-0.015", "y_A", "z_A"], rotation: [{x: "s_D"}, {y: "pi/2"}],
       size: [0.22, 0.22, 0.01], color: [0.7, 0.15, 0.1, 0.5]}
    - {shape: cube, position: ["-0.01", "y_A", "z_A"], rotation: [{x: "s_D"}],
       size: [0.015, 0.2, 0.015], color: [0.5, 0.1, 0.1, 1]}
    - {shape: cube, position: ["-0.01", "y_A", "z_A"], rotation: [{x: "s_D + pi/2"}],
       size: [0.015, 0.2, 0.015], color: [0.5, 0.1, 0.1, 1]}
    - {shape: cylinder, position: [0, "y_A + cos(s_D)*r", "z_A + sin(s_D)*r"],
       rotation: [{y: "pi/2"}], size: [0.025, 0.025, 0.03], color: [0.9, 0.6, 0.1, 1]}
  lagrangian:
    kinetic: "0.5*I_c*s_D_dot^2"
    dissipation: "0.5*D_c*s_D_dot^2"
  reaction:
    f_b:  [1, 0, 0, 0, 0, 0]
    f_c:  [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0: [0, 0, 0, 0, 1, 0]
    m_z0: [0, 0, 0, 0, 0, 1]
  active:
    f_t:  [0, "-sin(s_D)", "cos(s_D)", 0, 0, 0]
task:
  rate: 1000
  duration: 3.0
  force:
    f_t: {waypoints: [0, "M/r"], max_velocity: 20, max_acceleration: 100, max_jerk: 2000}
  redundancy: {objective: min_torque}
