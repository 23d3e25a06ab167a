# yaml-language-server: $schema=../../schemas/task.schema.json
hybridtask: 1
name: crank-free-knob-urdf
description: >
  The crank of crank_free_knob.yaml as a URDF object (tasks/objects/crank.urdf): the same task.
  Paper V-A. A 6-R arm turns a crank with inertia in the vertical plane x = 0; the knob is
  free to rotate in the hand (k = 1: the hand's roll s_K about the knob axis b ∥ x0; d = 1:
  the crank angle s_D from y0). One full turn at bounded speed, motion mode (39).
parameters:     # r, I_c, m_c, l_c, D_c are the URDF's
  y_A: 0.45     # crank axis position [m]
  z_A: 0.35
robot:
  urdf: ../../tasks/robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, -1.5707963267948966, 0]}   # C's x axis = flange axis
  seed: [-1.155, -2.148, -1.499, 0.506, 0.416, -1.571]   # IK seed of the initial pose
  armature: 0.1   # reflected rotor inertia [kg·m²] (not in URDF)
environment:
  urdf: ../../tasks/objects/crank.urdf
  frame: knob
  placement: {xyz: [0, "y_A", "z_A"]}
  kinematic:
    s_K: {initial: 0.0}
  dynamic:
    s_D: {joint: crank, initial: 0.0}
  rotation: [{x: "s_K - s_D"}]            # the hand's roll s_K is absolute: C = Rx(s_D) Rx(s_K − s_D)
  reaction:                               # Y_R of (44)
    f_b:  [1, 0, 0, 0, 0, 0]
    f_c:  [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0: [0, 0, 0, 0, 1, 0]
    m_z0: [0, 0, 0, 0, 0, 1]
  active:                                 # Y_A of (44): λ_A is the tangential force [N]
    f_t:  [0, "-sin(s_D)", "cos(s_D)", 0, 0, 0]
task:
  rate: 1000
  duration: 4.0
  motion:
    s_D: {waypoints: [0.0, "2*pi"], max_velocity: 3.0, max_acceleration: 6.0, max_jerk: 60}
  redundancy: {objective: min_torque}
  feedback: {bandwidth: 50}   # simulate's hybrid controller: kp = 2500, kd = 100 (ζ = 1)
checks:
  torque_limits: true
