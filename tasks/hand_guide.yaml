# Hand-guiding: the left arm in gravity-compensated free-drive for 30 s (move it by hand), then held where it was
# left. On a real R1 stand by the arm; in the simulator nothing pushes it, so it stays where it is.
name: hand_guide
description: Free-drive the left arm for 30 s, then hold it, then return to ready.
steps:
  - move_joints: {name: ready, pose: ready}
  - free_drive: {name: guide the left arm, arm: left, duration_s: 30}
  - hold: {name: hold, duration_s: 2, tolerance_m: 0.005}
  - move_joints: {name: ready again, pose: ready}
