# yaml-language-server: $schema=../schemas/sweep.schema.json
hybridtask_sweep: 1
name: crank-base-map
description: >
  Where may the 6-R arm's base stand so that it turns the crank (one full turn in 4 s)
  within its torque, velocity and joint limits and away from jamming? The base moves over
  a 21 × 21 grid of ±0.5 m in x and y (0.05 m steps) around the task's placement, wide
  enough to find the edges of the feasible region; validate and compile per point.
task: ../tasks/crank_free_knob.yaml
run: compile
axes:
  base_x: {vary: robot.base.x, linspace: [-0.5, 0.5, 21]}   # [m]
  base_y: {vary: robot.base.y, linspace: [-0.5, 0.5, 21]}   # [m]
