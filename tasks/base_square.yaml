# The base only: a 1 m square driven closed-loop on odometry, each corner turned on the spot, back to the start.
# Needs 1.5 m of free floor around the robot.
name: base_square
description: Drive a 1 m square on odometry and return to the start pose.
steps:
  - drive: {name: side 1, displacement: [1.0, 0.0, 0.0], max_speed: 0.4, timeout_s: 30}
  - drive: {name: side 2, displacement: [0.0, 1.0, 0.0], max_speed: 0.4, timeout_s: 30}
  - drive: {name: side 3, displacement: [-1.0, 0.0, 0.0], max_speed: 0.4, timeout_s: 30}
  - drive: {name: side 4, displacement: [0.0, -1.0, 0.0], max_speed: 0.4, timeout_s: 30}
  - drive: {name: turn, displacement: [0.0, 0.0, 1.57], max_omega: 0.6, timeout_s: 30}
  - drive: {name: turn back, displacement: [0.0, 0.0, -1.57], max_omega: 0.6, timeout_s: 30}
