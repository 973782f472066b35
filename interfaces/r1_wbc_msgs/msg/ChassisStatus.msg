# The swerve base as the controller drives it (part of ControllerStatus). Twists in base_link: linear m/s,
# angular rad/s.
string mode                       # driving, stopped, braking, remote
geometry_msgs/Twist target        # the requested twist, after clamping to the limits
geometry_msgs/Twist commanded     # the ramped twist sent this tick
geometry_msgs/Twist measured      # from the measured modules (least squares)
float64 slip_residual             # m/s, residual of that least-squares fit
float64 odom_x                    # m, base_link in odom
float64 odom_y                    # m
float64 odom_yaw                  # rad
string[] warnings                 # the latest clamped or refused twists, in words
