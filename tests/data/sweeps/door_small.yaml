hybridtask_sweep: 1
name: door-small
task: ../../../tasks/door_closer.yaml
run: compile
fixed: {task.rate: 100}
axes:
  time_scale: {vary: task.motion.s_D.times, mode: scale, values: [0.3, 1.0, 1.2]}
