# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: drawer-friction
description: >
  A drawer on a rail along x0 with Coulomb friction (smoothed) and viscous damping. The hand
  holds the drawer's handle rigidly (k = 0, d = 1) and pulls it open in force mode (33):
  the pulling force λ_A ramps to 6 N, holds, and is released; the drawer's motion follows
  from its dynamics (35).
parameters:
  x_0: 0.65        # handle position, drawer closed [m]
  y_0: 0.10
  z_0: 0.25
  m_d: 3.0         # drawer mass [kg]
  F_c: 4.0         # Coulomb friction [N]
  v_eps: 0.01      # smoothing speed of the friction [m/s]
  b_d: 10.0        # viscous damping [N·s/m]
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}
  seed: [-2.742, -2.181, -1.764, 0.804, -1.171, -1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic: {}
  dynamic:
    s_D: {initial: 0.0}      # drawer opening, towards the robot (-x) [m]
  pose:
    position: ["x_0 - s_D", "y_0", "z_0"]
    rotation: [{y: "pi/2"}]  # flange axis along +x, into the handle
  scene:                                  # drawn on /scene: drawer box, cabinet, handle
    - {shape: cube, position: ["x_0 - s_D + 0.2", "y_0", "z_0"], size: [0.36, 0.3, 0.14],
       color: [0.6, 0.45, 0.3, 0.8]}
    - {shape: cube, position: ["x_0 + 0.21", "y_0", "z_0"], size: [0.4, 0.34, 0.2],
       color: [0.5, 0.5, 0.55, 0.25]}
    - {shape: cylinder, position: ["x_0 - s_D", "y_0", "z_0"], rotation: [{x: "pi/2"}],
       size: [0.02, 0.02, 0.1], color: [0.9, 0.6, 0.1, 1]}
  lagrangian:
    kinetic: "0.5*m_d*s_D_dot^2"
    dissipation: "0.5*b_d*s_D_dot^2"
    force: {s_D: "-F_c*s_D_dot/sqrt(s_D_dot^2 + v_eps^2)"}
task:
  rate: 1000
  duration: 3.0
  force:
    lambda_s_D: {samples: [[0, 0], [0.5, 6], [1.5, 6], [2.0, 0], [3.0, 0]]}
  redundancy: {objective: min_torque}
