# yaml-language-server: $schema=../../../schemas/task.schema.json
hybridtask: 1
name: jamming-wrist
description: >
  A purely kinematic contact (k = 5, d = 0) that only forbids rotation about the world x
  axis, held at the wrist-singular configuration q = [0, -1.0, 1.4, -0.4, 0, 0.3] of arm6
  (q4 = -q2 - q3, q5 = 0): no joint axis has an x component there, so the reaction moment
  about x lies in ker J^T and J^T Y_R loses rank (Remark 7: jamming).
  p0 and (roll0, pitch0, yaw0) are k(q) at that configuration.
parameters:
  px: 0.5906843896430903
  py: 0.19180000000000003
  pz: 0.1994231783583651
  roll0: -1.570796326794897
  pitch0: 0.29999999999999993
  yaw0: 0.0
robot:
  urdf: ../../../tasks/robots/arm6.urdf
  frame: tool0
  seed: [0.0, -1.0, 1.4, -0.4, 0.0, 0.3]
environment:
  kinematic:
    x: {initial: 0.0}
    y: {initial: 0.0}
    z: {initial: 0.0}
    a: {initial: 0.0}
    b: {initial: 0.0}
  dynamic: {}
  pose:
    position: ["px + x", "py + y", "pz + z"]
    rotation: [{y: "a"}, {z: "b"}, {z: "yaw0"}, {y: "pitch0"}, {x: "roll0"}]
task:
  rate: 1000
  duration: 0.2
  redundancy: {objective: min_torque}
