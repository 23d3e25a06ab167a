hybridtask_sweep: 1
name: crank-robust-small
task: ../../../tasks/crank_free_knob.yaml
run: simulate
controller: hybrid
fixed: {task.duration: 0.5, task.rate: 200, "task.motion.s_D.waypoints[1]": 0.1}
samples: 2
seed: 3
axes:
  mass: {vary: simulate.scale.m_c, uniform: [1.0, 1.2]}
  axis_dy: {vary: simulate.set.y_A, mode: add, normal: [0.0, 0.0025], unit: m}
