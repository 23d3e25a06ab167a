# BAD: robot.tool.rpy uses the parameter r -> a constant expression only, the parameter named
hybridtask: 1
name: crank-free-knob
parameters: {r: 0.12, y_A: 0.45, z_A: 0.35, I_c: 0.03, m_c: 1.0, l_c: 0.06, D_c: 0.05, g: 9.81}
robot:
  urdf: ../../tasks/robots/arm6.urdf
  frame: tool0
  tool: {xyz: [0, 0, 0.05], rpy: [0, "-pi/2 + r", 0]}
  seed: [-1.155, -2.148, -1.499, 0.506, 0.416, -1.571]
environment:
  kinematic:
    s_K: {initial: 0.0}
  dynamic:
    s_D: {initial: 0.0}
  pose:
    position: ["0", "y_A + r*cos(s_D)", "z_A + r*sin(s_D)"]
    rotation: [{x: "s_K"}]
  lagrangian:
    kinetic: "0.5*I_c*s_D_dot^2"
    potential: "g*l_c*m_c*sin(s_D)"
    dissipation: "0.5*D_c*s_D_dot^2"
  reaction:
    f_b:  [1, 0, 0, 0, 0, 0]
    f_c:  [0, "cos(s_D)", "sin(s_D)", 0, 0, 0]
    m_y0: [0, 0, 0, 0, 1, 0]
    m_z0: [0, 0, 0, 0, 0, 1]
  active:
    f_t:  [0, "-sin(s_D)", "cos(s_D)", 0, 0, 0]
task:
  rate: 1000
  duration: 4.0
  motion:
    s_D: {waypoints: [0.0, "2*pi"], max_velocity: 3.0, max_acceleration: 6.0, max_jerk: 60}
  redundancy: {objective: min_torque}
checks:
  torque_limits: true
