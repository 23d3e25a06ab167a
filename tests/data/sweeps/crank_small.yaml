hybridtask_sweep: 1
name: crank-small
task: ../../../tasks/crank_free_knob.yaml
run: compile
fixed: {task.duration: 0.5, task.rate: 200, "task.motion.s_D.waypoints[1]": 0.2,
        checks.tolerances.s_tracking_rad: 1.0e-3}
axes:
  base_x: {vary: robot.base.x, values: [0.0, 0.02]}
  base_y: {vary: robot.base.y, values: [0.0, 5.0]}
