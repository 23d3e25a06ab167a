# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: impedance-body
description: >
  Remark 1's generalized impedance (k = 0, d = 6): a rigidly grasped body (mass m, isotropic
  inertia I) held by springs and dampers in all six directions. s = (x, y, z, a, b, c) with
  R = Rx(a) Ry(b) Rz(c), so the rotational kinetic energy 1/2 I |w|^2 has the exact
  cross term 2 sin(b) a_dot c_dot. Y_R is empty; the body is moved by motion profiles.
parameters:
  x_0: 0.45
  y_0: 0.0
  z_0: 0.35
  m: 1.5           # body mass [kg]
  I: 0.004         # isotropic inertia [kg·m²]
  k_t: 400.0       # translational stiffness [N/m]
  k_r: 8.0         # rotational stiffness [N·m/rad]
  c_t: 10.0        # translational damping [N·s/m]
  c_r: 0.1         # rotational damping [N·m·s/rad]
  g: 9.81
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}
  seed: [-0.351, -1.782, 1.936, -0.154, -1.219, 1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic: {}
  dynamic:
    x: {initial: 0.0}
    y: {initial: 0.0}
    z: {initial: 0.0}
    a: {initial: 0.0}
    b: {initial: 0.0}
    c: {initial: 0.0}
  pose:
    position: ["x_0 + x", "y_0 + y", "z_0 + z"]
    rotation: [{y: "pi/2"}, {x: "a"}, {y: "b"}, {z: "c"}]
  scene:                                  # drawn on /scene: the body at C, its rest pose
    - {shape: cube, position: ["x_0 + x", "y_0 + y", "z_0 + z"],
       rotation: [{y: "pi/2"}, {x: "a"}, {y: "b"}, {z: "c"}], size: [0.08, 0.08, 0.08],
       color: [0.2, 0.5, 0.8, 0.6]}
    - {shape: cube, position: ["x_0", "y_0", "z_0"], rotation: [{y: "pi/2"}],
       size: [0.08, 0.08, 0.08], color: [0.5, 0.5, 0.5, 0.2]}
  lagrangian:
    kinetic: "0.5*m*(x_dot^2 + y_dot^2 + z_dot^2) + 0.5*I*(a_dot^2 + b_dot^2 + c_dot^2 + 2*sin(b)*a_dot*c_dot)"
    potential: "0.5*k_t*(x^2 + y^2 + z^2) + 0.5*k_r*(a^2 + b^2 + c^2) + m*g*z"
    dissipation: "0.5*c_t*(x_dot^2 + y_dot^2 + z_dot^2) + 0.5*c_r*(a_dot^2 + b_dot^2 + c_dot^2)"
task:
  rate: 1000
  motion:
    x: {waypoints: [0, 0.04, 0], max_velocity: 0.1, max_acceleration: 0.5, max_jerk: 5}
    y: {waypoints: [0, -0.03], max_velocity: 0.1, max_acceleration: 0.5, max_jerk: 5}
    z: {waypoints: [0, 0.02], max_velocity: 0.1, max_acceleration: 0.5, max_jerk: 5}
    a: {waypoints: [0, 0.2], max_velocity: 0.5, max_acceleration: 2, max_jerk: 20}
    b: {waypoints: [0, 0.15], max_velocity: 0.5, max_acceleration: 2, max_jerk: 20}
    c: {waypoints: [0, -0.2], max_velocity: 0.5, max_acceleration: 2, max_jerk: 20}
  redundancy: {objective: min_torque}
