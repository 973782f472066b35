# A hand goal beyond the arms' reach, reached with the base's help (move_hands with plan: true and move_base: true):
# the planner (`r1-wbc planner`, beside the controller) says where the base should stand, the base drives there on
# odometry and stops, then one planned move of torso and arms reaches the goal, which stays where it was in the world.
name: reach_beyond
description: The left hand 1.2 m ahead of where it starts and 0.2 m up, the base moving for it; held there at the end.
steps:
  - move_joints: {name: start at the ready pose, pose: ready}
  - move_hands:
      name: left hand 1.2 m ahead, the base moving for it
      frame: base_link
      plan: true
      move_base: true
      left: {offset: [1.2, 0.0, 0.2]}
      timeout_s: 90
