# yaml-language-server: $schema=../schemas/task.schema.json
hybridtask: 1
name: crank-urdf-arm7
description: >
  Paper V-A's crank as an articulated object (objects/crank.urdf) turned by the redundant 7-R
  arm: the knob free in the hand (k = d = 1; the force bases of (44), λ_A the tangential force
  [N]). Half a turn in 3 s, motion mode (39); the seventh joint's
  self-motion resolved by the null-space posture objective.
parameters:     # the crank's r, I_c, m_c, l_c, D_c are those of objects/crank.urdf
  y_A: 0.45     # crank axis position [m]
  z_A: 0.35
robot:
  urdf: robots/arm7.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, -1.5707963267948966, 0]}   # C's x axis = flange axis
  seed: [1.923, 0.352, -0.057, -1.941, -1.356, 1.361, -0.829]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  urdf: objects/crank.urdf
  frame: knob
  placement: {xyz: [0, "y_A", "z_A"]}   # the crank axis A
  kinematic:
    s_K: {initial: 0.0}
  dynamic:
    s_D: {joint: crank}
  rotation: [{x: "s_K - s_D"}]   # the hand's roll s_K, absolute: C turns by Rx(s_D)·Rx(s_K − s_D)
  reaction:                      # Y_R of (44)
    f_b:  [1, 0, 0, 0, 0, 0]
    f_c:  [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0: [0, 0, 0, 0, 1, 0]
    m_z0: [0, 0, 0, 0, 0, 1]
  active:                        # Y_A of (44): λ_A is the tangential force [N]
    f_t:  [0, "-sin(s_D)", "cos(s_D)", 0, 0, 0]
task:
  rate: 1000
  duration: 3.0
  motion:
    s_D: {waypoints: [0.0, "pi"], max_velocity: 2.0, max_acceleration: 4.0, max_jerk: 40}
  redundancy: {objective: posture, kp: 25, kd: 10}   # null-space posture: no self-motion drift
simulate:
  controller: hybrid   # feedforward is open loop on the seventh joint's self-motion
checks:
  torque_limits: true
