"""The swerve base: module kinematics, the chassis velocity path and odometry."""
