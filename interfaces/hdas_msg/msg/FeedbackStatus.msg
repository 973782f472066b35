# Error report of one driver group (arm, torso, chassis, gripper).
std_msgs/Header header
string name_id
FeedbackStatusDetail[] errors
