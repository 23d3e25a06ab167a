# yaml-language-server: $schema=../schemas/sweep.schema.json
hybridtask_sweep: 1
name: door-speed
description: >
  How fast can the door be opened, held and let close? The waypoint times scaled from
  0.3 × (shorter than the profile's limits allow: refused) up to 1.5 × the task's; validate
  and compile per point.
task: ../tasks/door_closer.yaml
run: compile
axes:
  time_scale: {vary: task.motion.s_D.times, mode: scale, linspace: [0.3, 1.5, 25]}
