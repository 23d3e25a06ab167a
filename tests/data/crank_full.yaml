# yaml-language-server: $schema=../../schemas/task.schema.json
hybridtask: 1                       # format version, required, must be 1
name: crank-free-knob               # required, [A-Za-z0-9_.-]+
description: Robot turning a crank with inertia, knob free in the hand (paper V-A)
parameters:                         # named numbers usable in every expression
  r: 0.12
  g: 9.81
  y_A: 0.45
  z_A: 0.35
  I_c: 0.03
  m_c: 1.0
  l_c: 0.06
  D_c: 0.05
  alpha: 0.5
robot:
  urdf: robots/dummy.urdf           # required; relative to this file
  frame: tool0                      # required; a frame of the URDF (link or fixed frame)
  tool: {xyz: [0, 0, 0.05], rpy: [0, 0, 0]}   # optional fixed offset of C from `frame`
  base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}      # optional placement of the robot base in W
  seed: [0.0, -1.2, 1.6, -0.4, 1.57, 0.0]     # optional IK seed (default: mid-range)
  damping: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]     # optional joint viscous damping D (or one number)
  limits:                                      # optional overrides of the URDF's limits
    effort: [150, 150, 150, 28, 28, 28]        # [N·m]   (each: a list of n numbers)
    velocity: [3.1, 3.1, 3.1, 3.1, 3.1, 3.1]   # [rad/s]
environment:
  kinematic:                        # ordered mapping name -> {initial, velocity}; may be {}
    s_K: {initial: 0.0}             # initial value (expression), velocity default 0
  dynamic:                          # ordered mapping; may be {} (d = 0)
    s_D: {initial: 0.0, velocity: 0.0}
  pose:                             # Γ(s): the contact frame C seen from the environment
    position: ["0", "y_A + r*cos(s_D)", "z_A + r*sin(s_D)"]   # three expressions [m]
    rotation: [{x: "s_K"}]          # elementary rotations composed left to right, R = R1 R2 ...
  lagrangian:                       # required iff d > 0; expressions in s_D, s_D_dot, parameters
    kinetic: "0.5*I_c*s_D_dot^2"    # K_E, quadratic in the rates
    potential: "g*l_c*m_c*sin(s_D)" # P_E (default 0)
    dissipation: "0.5*D_c*s_D_dot^2"  # Rayleigh R_E (default 0)
    force: {s_D: "0"}               # optional extra generalized force on each s_D (friction, motor)
  weights: {linear: 1, angular: "alpha^2"}   # optional W = diag(w_lin I3, w_ang I3), default 1
  reaction:                         # optional: named columns of Y_R, 6 expressions each (f; m)
    f_b:  [1, 0, 0, 0, 0, 0]
    f_c:  [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0: [0, 0, 0, 0, 1, 0]
    m_z0: [0, 0, 0, 0, 0, 1]
  active:                           # optional: named columns of Y_A, one per dynamic coordinate,
    f_t:  [0, "-sin(s_D)", "cos(s_D)", 0, 0, 0]   # in the order of `dynamic`
task:
  rate: 1000                        # [Hz], default 1000
  duration: 4.0                     # [s], optional: default the longest profile
  motion:                           # name of a coordinate (s_K or s_D) -> profile
    s_D: {waypoints: [0.0, 6.2832], max_velocity: 3.0, max_acceleration: 6.0, max_jerk: 60}
  force:                            # name of a force component (active or reaction) -> profile
    f_b: {samples: [[0, 0], [1, 2.0], [2, 0]]}   # a table (t [s], value), linear in between
    f_c: {csv: lambda.csv}          # two columns t,value; a header line allowed
  gains: {kp: 400, kd: 40}          # stabilizing PD on the nominal error (compile)
  redundancy:
    objective: min_torque           # min_torque | min_acceleration | posture
    posture: [0, -1.2, 1.6, -0.4, 1.57, 0]   # rest posture for `posture` (default: q0)
    kp: 50
    kd: 10
checks:
  torque_limits: true               # default true
  tolerances: {coupling_residual: 1e-9}   # overrides by check name
  constraints:                      # user contact constraints, checked at every sample
    - {name: pushing, expr: "f_t >= 0"}
    - {name: inside_disk, expr: "sqrt(m_y0^2 + m_z0^2) <= r*f_c"}
