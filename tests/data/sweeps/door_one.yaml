hybridtask_sweep: 1
name: door-one
task: ../../../tasks/door_closer.yaml
run: compile
fixed: {task.rate: 100}
axes:
  time_scale: {vary: task.motion.s_D.times, mode: scale, values: [1.0]}
