# Hands only: reach with each hand in turn, then both, and back. Works on the simulated R1 and a real one.
name: reach
description: Each hand reaches forward and up, both hands rise together, then back to the ready pose.
steps:
  - move_joints: {name: ready, pose: ready}
  - move_hands: {name: left forward, frame: base_link, left: {offset: [0.15, 0.0, 0.10]}}
  - move_hands: {name: left back, frame: base_link, left: {offset: [-0.15, 0.0, -0.10]}}
  - move_hands: {name: right forward, frame: base_link, right: {offset: [0.15, 0.0, 0.10]}}
  - move_hands: {name: right back, frame: base_link, right: {offset: [-0.15, 0.0, -0.10]}}
  - move_hands:
      name: both up
      frame: base_link
      left: {position: [-0.05, 0.15, 0.62]}
      right: {position: [-0.05, -0.15, 0.62]}
  - move_joints: {name: ready again, pose: ready}
