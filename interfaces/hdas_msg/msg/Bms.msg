# Battery management system: voltage (V), current (A), capital (state of charge, %).
std_msgs/Header header
float32 voltage
float32 current
float32 capital
