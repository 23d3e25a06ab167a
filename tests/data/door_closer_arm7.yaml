# yaml-language-server: $schema=../../schemas/task.schema.json
hybridtask: 1
name: door-closer-arm7
description: >
  Issue 9's case: the door of tasks/door_closer.yaml turned by the 7-R arm under min_torque.
  The path is reachable by (clamped) IK, but compile's self-motion runs into the joint limits
  at 10× the velocity limits: validate must say so.
parameters:
  x_h: 0.45       # hinge axis position [m]
  y_h: -0.35
  z_h: 0.5       # handle height [m]
  l_h: 0.40       # hinge-to-handle distance [m]
  I_d: 0.35       # door inertia about the hinge [kg·m²]
  k_c: 2.5        # closer stiffness [N·m/rad]
  theta_0: -0.3   # closer rest angle (preload) [rad]
  c_d: 0.8        # closer damping [N·m·s/rad]
robot:
  urdf: ../../tasks/robots/arm7.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}
  seed: [0.779, -0.699, -0.632, -2.542, -2.641, 2.607, -0.843]
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic: {}
  dynamic:
    s_D: {initial: 0.0}
  pose:
    position: ["x_h - l_h*sin(s_D)", "y_h + l_h*cos(s_D)", "z_h"]
    rotation: [{z: "s_D"}, {y: "pi/2"}]   # flange axis along +x of the door leaf
  lagrangian:
    kinetic: "0.5*I_d*s_D_dot^2"
    potential: "0.5*k_c*(s_D - theta_0)^2"
    dissipation: "0.5*c_d*s_D_dot^2"
task:
  rate: 1000
  motion:
    s_D: {waypoints: [0.0, 0.6, 0.6, 0.3], times: [2.0, 2.5, 4.0],
          max_velocity: 0.8, max_acceleration: 2.0, max_jerk: 20}
  redundancy: {objective: min_torque}
