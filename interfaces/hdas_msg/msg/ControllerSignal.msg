# Remote controller sticks; mode 2 = chassis driven by the remote controller, 5 = by the host computer.
float32 left_x_axis
float32 left_y_axis
float32 right_x_axis
float32 right_y_axis
uint8 mode
