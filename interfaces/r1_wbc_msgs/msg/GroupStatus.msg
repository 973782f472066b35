# One group of the R1 as the controller sees it (part of ControllerStatus).
string name                       # torso, left_arm, right_arm, left_gripper, right_gripper, chassis
string mode                       # torso and arms: hold, free_drive, joint_move, ik; grippers: stroke;
                                  # chassis: driving, stopped, braking, remote
string safety_state               # ok, hold, damped_hold, yielded
string safety_reason              # why, when not ok ("" when ok)
string driver_error               # the latched driver error, in words ("" none)
float64 feedback_age              # s since the latest fresh feedback of the group (our monotonic clock)
float64 tracking_error            # torso and arms: max |measured position - commanded p_des|, rad
float64 gain_scale                # torso and arms: share of the configured kp sent (1 full, lower in a damped hold)
bool has_target                   # arms: a hand target is active
geometry_msgs/Pose target         # arms: the hand target (gripper_link in base_link, at the commanded configuration)
string target_frame               # arms: the frame the target is tracked in (base_link, torso_link4 or odom)
bool held_in_world                # arms: the hand keeps its pose in odom while the base moves (hold_in_world_*)
float64 target_position_error     # arms: m, the IK's hand against its smoothed target
float64 target_orientation_error  # arms: rad
string limited_by                 # arms: why the target is not reached ("" reached, or no target)
string[] torque_limited           # torso and arms: joints whose feedforward was clamped to its limit
float64 stroke_mm                 # grippers: commanded stroke, mm
string command_note               # how the group's latest command was read, where not plain ("" none)
