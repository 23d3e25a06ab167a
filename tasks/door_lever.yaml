# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: door-lever
description: >
  A cabinet door with a lever handle, from its URDF (objects/door.urdf; d = 2: the hinge and
  the handle angles [rad], the latch bolt locked). The hand holds the lever's grip rigidly
  (k = 0). It presses the lever down in force mode (λ_handle, the torque about the handle's
  axis, to −0.6 N·m against the handle's return spring) and, with the lever held down, opens
  the door by 0.4 rad in motion mode against a closer spring: one coordinate by force, the
  other by motion.
parameters:
  x_d: 0.60        # hinge axis position [m]
  y_d: -0.25
  z_d: 0.30        # handle height [m]
  k_c: 2.5         # closer stiffness [N·m/rad]
  theta_0: -0.3    # closer rest angle (preload) [rad]
  k_h: 1.5         # handle return spring [N·m/rad]
  tau_h: 0.05886   # the spring's preload against its stop: the lever's weight, 0.2·9.81·0.03 [N·m]
robot:
  urdf: robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}
  seed: [0.096, -1.44, 1.74, -0.3, -1.667, 1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  urdf: objects/door.urdf
  frame: handle_grip
  offset: {rpy: [0, "pi/2", 0]}        # flange axis along +x, into the door
  placement: {xyz: ["x_d", "y_d", "z_d"]}
  dynamic:
    hinge: {initial: 0.0}
    handle: {initial: 0.0}
  locked: {latch: 0.0}                 # the bolt, held retracted [m]
  force:
    hinge: "-k_c*(hinge - theta_0)"    # the closer
    handle: "-k_h*handle - tau_h"      # the return spring, preloaded
task:
  rate: 1000
  duration: 3.0
  motion:
    hinge: {waypoints: [0.0, 0.0, 0.4], times: [0.8, 2.8],
            max_velocity: 0.6, max_acceleration: 2.0, max_jerk: 20}
  force:
    lambda_handle: {samples: [[0, 0], [0.5, -0.6], [3.0, -0.6]]}
  redundancy: {objective: min_torque}
