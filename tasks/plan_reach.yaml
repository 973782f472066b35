# Planned reaches: hand goals the live IK stalls before (the left hand behind the shoulder), reached by one planned,
# synchronised joint move of torso and arms each (move_hands with plan: true, through /r1_wbc/plan_hands). Needs
# the planner beside the controller: `r1-wbc planner` (its first searches take seconds while it compiles).
name: plan_reach
description: The left hand reaches behind the shoulder and the right one high, planned; then back, planned.
steps:
  - move_joints: {name: start at the ready pose, pose: ready}
  - move_hands:
      name: left hand behind the shoulder, right hand high
      frame: base_link
      plan: true
      left: {position: [-0.964, 0.418, 1.071], orientation: [-0.0389, -0.9512, 0.1998, 0.2321]}
      right: {position: [0.709, 0.359, 1.475], orientation: [0.7353, 0.1592, 0.2271, 0.6184]}
      timeout_s: 90
  - move_hands:
      name: back to the ready pose's hands
      frame: base_link
      plan: true
      left: {position: [-0.084, 0.193, 0.46], orientation: [-0.1619, 0.7989, -0.1151, 0.5677]}
      right: {position: [-0.084, -0.193, 0.46], orientation: [0.1619, 0.7989, 0.1151, 0.5677]}
      timeout_s: 90
  - move_joints: {name: finish at the ready pose, pose: ready}
