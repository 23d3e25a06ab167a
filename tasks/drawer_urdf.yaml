# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: drawer-urdf
description: >
  drawer_friction.yaml with the drawer from its URDF (objects/drawer.urdf: 3 kg on a rail,
  <dynamics damping="10" friction="4">, the friction smoothed at friction_velocity). The hand
  holds the handle rigidly (k = 0, d = 1: the joint slide [m]) and pulls it open in force mode
  (33): λ_slide ramps to 6 N, holds, and is released.
parameters:
  x_0: 0.65        # handle position, drawer closed [m]
  y_0: 0.10
  z_0: 0.25
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}
  seed: [-2.742, -2.181, -1.764, 0.804, -1.171, -1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  urdf: objects/drawer.urdf
  frame: handle
  offset: {rpy: [0, "pi/2", 0]}     # flange axis along +x, into the handle
  placement: {xyz: ["x_0", "y_0", "z_0"]}
  friction_velocity: 0.01           # [m/s]
task:
  rate: 1000
  duration: 3.0
  force:
    lambda_slide: {samples: [[0, 0], [0.5, 6], [1.5, 6], [2.0, 0], [3.0, 0]]}
  redundancy: {objective: min_torque}
