"""Arms and torso control: measured state, validated commands, dynamics, IK, trajectories, the controller, the loop."""
