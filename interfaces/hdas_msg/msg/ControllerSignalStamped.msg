std_msgs/Header header
ControllerSignal data
