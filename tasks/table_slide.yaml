# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: table-slide
description: >
  A purely kinematic contact (Remark 4, d = 0): a flat tool pressed on a rigid table slides
  in x and y and turns about the table's normal (k = 3). Y_A is empty; Y_R (3 columns) is
  the normal force and the two tilting moments. The tool presses with 10 N while it moves.
parameters:
  z_t: 0.10        # table height [m]
  x_0: 0.45
  y_0: 0.15
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.03], rpy: [3.141592653589793, 0, 0]}   # C's z = table normal (up)
  seed: [0.089, -1.328, 2.158, -2.401, 1.571, 1.66]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  kinematic:
    x: {initial: "x_0"}
    y: {initial: "y_0"}
    theta: {initial: 0.0}
  dynamic: {}
  pose:
    position: ["x", "y", "z_t"]
    rotation: [{z: "theta"}]
  scene:                                  # drawn on /scene: the table top under C
    - {shape: cube, position: ["x_0", "y_0", "z_t - 0.01"], size: [0.6, 0.6, 0.02],
       color: [0.6, 0.45, 0.3, 0.7]}
  reaction:
    f_z: [0, 0, -1, 0, 0, 0]   # pressing down on the table [N]
    m_x: [0, 0, 0, 1, 0, 0]
    m_y: [0, 0, 0, 0, 1, 0]
task:
  rate: 1000
  motion:
    x:     {waypoints: ["x_0", "x_0 + 0.1", "x_0"], max_velocity: 0.2, max_acceleration: 1.0, max_jerk: 10}
    y:     {waypoints: ["y_0", "y_0 - 0.1"], max_velocity: 0.2, max_acceleration: 1.0, max_jerk: 10}
    theta: {waypoints: [0, 0.5], max_velocity: 1.0, max_acceleration: 2.0, max_jerk: 20}
  force:
    f_z: {waypoints: [0, 10], max_velocity: 40, max_acceleration: 400, max_jerk: 4000}
  redundancy: {objective: min_torque}
checks:
  constraints:
    - {name: pressing, expr: "f_z >= 0"}
