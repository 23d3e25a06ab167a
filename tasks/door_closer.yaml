# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: door-closer
description: >
  A cabinet door on a vertical hinge with a closer spring (preloaded torsion spring and
  damper). The hand holds the handle rigidly (k = 0, d = 1: the door angle s_D) and opens
  the door by 0.6 rad, holds it, and lets it close halfway, in motion mode. λ_A is the
  generalized force on s_D: the torque about the hinge [N·m].
parameters:
  x_h: 0.55       # hinge axis position [m]
  y_h: -0.25
  z_h: 0.30       # handle height [m]
  l_h: 0.40       # hinge-to-handle distance [m]
  I_d: 0.35       # door inertia about the hinge [kg·m²]
  k_c: 2.5        # closer stiffness [N·m/rad]
  theta_0: -0.3   # closer rest angle (preload) [rad]
  c_d: 0.8        # closer damping [N·m·s/rad]
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}
  seed: [0.096, -1.44, 1.74, -0.3, -1.667, 1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic: {}
  dynamic:
    s_D: {initial: 0.0}
  pose:
    position: ["x_h - l_h*sin(s_D)", "y_h + l_h*cos(s_D)", "z_h"]
    rotation: [{z: "s_D"}, {y: "pi/2"}]   # flange axis along +x of the door leaf
  scene:                                  # drawn on /scene: door leaf, hinge, handle
    - {shape: cube, position: ["x_h - 0.55*l_h*sin(s_D) + 0.04*cos(s_D)",
                               "y_h + 0.55*l_h*cos(s_D) + 0.04*sin(s_D)", "z_h"],
       rotation: [{z: "s_D"}], size: [0.02, 0.5, 0.6], color: [0.6, 0.45, 0.3, 0.6]}
    - {shape: cylinder, position: ["x_h", "y_h", "z_h"], size: [0.03, 0.03, 0.6],
       color: [0.3, 0.3, 0.3, 1]}
    - {shape: cylinder, position: ["x_h - l_h*sin(s_D)", "y_h + l_h*cos(s_D)", "z_h"],
       rotation: [{z: "s_D"}, {y: "pi/2"}], size: [0.02, 0.02, 0.05], color: [0.9, 0.6, 0.1, 1]}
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
