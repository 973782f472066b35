# The grippers: open, close half-way, close. Strokes in mm (0 closed .. 100 open).
name: grippers
description: Open both grippers, close them half-way, then close them.
steps:
  - gripper: {name: open, left: 100, right: 100}
  - gripper: {name: half, left: 50, right: 50}
  - wait: {name: pause, duration_s: 1}
  - gripper: {name: closed, left: 0, right: 0}
