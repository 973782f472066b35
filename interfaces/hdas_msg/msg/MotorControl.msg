# One motor command per joint of a group (driver order). Hybrid mode: tau = kp*(p_des - p) + kd*(v_des - v) + t_ff.
# Servo mode: p_des = positions, v_des = per-joint maximum speed, t_ff = per-joint maximum torque.
std_msgs/Header header
string name
float32[] p_des
float32[] v_des
float32[] kp
float32[] kd
float32[] t_ff
uint8 mode
