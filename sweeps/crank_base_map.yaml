# yaml-language-server: $schema=../schemas/sweep.schema.json
hybridtask_sweep: 1
name: crank-base-map
description: >
  Where may the 6-R arm's base stand so that it turns the crank (one full turn in 4 s)
  within its torque, velocity and joint limits and away from jamming? The base moves over
  a 21 × 21 grid of ±0.15 m in x and y around the task's placement; validate and compile
  per point.
task: ../tasks/crank_free_knob.yaml
run: compile
axes:
  base_x: {vary: robot.base.x, linspace: [-0.15, 0.15, 21]}   # [m]
  base_y: {vary: robot.base.y, linspace: [-0.15, 0.15, 21]}   # [m]
