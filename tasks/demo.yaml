# The tour of r1_wbc that `r1-wbc demo` (and `make demo`) runs on the simulated R1. Runs on a real R1 too with
# `r1-wbc task tasks/demo.yaml` (the push in the free-drive step happens only in the simulator).
# Units: m, rad, s, mm, N. Frames: any frame of the model (base_link, torso_link4, left_gripper_link, ...).
name: demo
description: Both hands reach, the torso bends, the base drives, an arm is guided by hand, then back to ready.
steps:
  - move_joints: {name: start at the ready pose, pose: ready}
  - gripper: {name: open both grippers, left: 80, right: 80}
  - move_hands:
      name: left hand forward and up
      frame: base_link
      left: {offset: [0.15, 0.0, 0.10]}
  - move_hands:
      name: left hand turns 0.4 rad about z
      frame: base_link
      left: {offset: [0.0, 0.0, 0.0], orientation: [-0.3174, 0.7508, 0.0, 0.5793]}
  - move_joints: {name: back to ready, pose: ready}
  - move_hands:
      name: both hands up together
      frame: base_link
      left: {position: [-0.05, 0.15, 0.62]}
      right: {position: [-0.05, -0.15, 0.62]}
  - move_hands:
      name: right hand reaches low, the torso bends
      frame: base_link
      right: {position: [0.47, -0.25, 0.39], position_only: true}
      timeout_s: 30
  - move_joints: {name: torso leans and turns, torso: [0.85, -1.60, -1.05, 0.2]}
  - move_joints: {name: ready again, pose: ready}
  - gripper: {name: close both grippers, left: 10, right: 10}
  - drive: {name: drive forward, twist: [0.3, 0.0, 0.0], duration_s: 3.0}
  - drive: {name: drive sideways, twist: [0.0, -0.2, 0.0], duration_s: 3.0}
  - drive: {name: back to the start, displacement: [-0.55, 0.35, 0.0], timeout_s: 30}
  - drive: {name: turn on the spot, displacement: [0.0, 0.0, 0.6], timeout_s: 30}
  - free_drive:
      name: guide the left arm by hand
      arm: left
      duration_s: 6.0
      push: {force: [3.0, 0.0, 0.0], duration_s: 0.5, start_s: 1.0}  # a gentle hand; simulator only
  - hold: {name: hold where it was left, duration_s: 3.0}
  - move_joints: {name: finish at the ready pose, pose: ready}
