# yaml-language-server: $schema=../schemas/sweep.schema.json
hybridtask_sweep: 1
name: crank-robustness
description: >
  Monte Carlo robustness of the hybrid controller on a perturbed crank: the plant's crank
  up to 20 % heavier (mass and inertia), its friction up to doubled, the crank axis up to
  5 mm off in y and z (the controller keeps the nominal model).
task: ../tasks/crank_free_knob.yaml
run: simulate
controller: hybrid
samples: 200
seed: 1
axes:
  mass: {vary: simulate.scale.m_c, uniform: [1.0, 1.2]}
  inertia: {vary: simulate.scale.I_c, uniform: [1.0, 1.2]}
  friction: {vary: simulate.scale.D_c, log_uniform: [1.0, 2.0]}
  axis_dy: {vary: simulate.set.y_A, mode: add, normal: [0.0, 0.0025], unit: m}
  axis_dz: {vary: simulate.set.z_A, mode: add, normal: [0.0, 0.0025], unit: m}
