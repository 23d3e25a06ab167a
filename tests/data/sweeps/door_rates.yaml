hybridtask_sweep: 1
name: door-rates
task: ../../../tasks/door_closer.yaml
run: compile
axes:   # point 0 compiles in a moment, points 1 and 2 take seconds each
  rate: {vary: task.rate, values: [100, 20000, 20001]}
