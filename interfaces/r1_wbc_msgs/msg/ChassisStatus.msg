# The swerve base as the controller drives it (part of ControllerStatus). Twists in base_link: linear m/s,
# angular rad/s.
string mode                       # driving, stopped, braking, remote (mode 2, not commanded)
uint8 remote_mode                 # /controller mode last heard: 2 remote controller, 5 host, 0 none yet
string driven_by                  # host, hand targets (the base in the IK), remote sticks, or remote, not commanded
bool follows_hands                # /r1_wbc/base_follows_hands: hand targets in odom may move the base
geometry_msgs/Twist target        # the requested twist, after clamping to the limits
geometry_msgs/Twist commanded     # the twist this tick's module set points deliver (their forward kinematics)
geometry_msgs/Twist measured      # from the measured modules (least squares)
float64 slip_residual             # m/s, residual of that least-squares fit
float64 odom_x                    # m, base_link in odom
float64 odom_y                    # m
float64 odom_yaw                  # rad
float64 tip_over_margin           # m/s², the acceleration the current pose allows (centre of mass over the wheels)
string limited_by                 # what holds the base back this tick ("tip-over margin 1.46 m/s²"), or ""
uint32 command_timeouts           # how often a twist stream has gone silent for chassis.command_timeout (the base
                                  # then ramped to zero) since the controller started
string[] warnings                 # the latest clamped or refused twists, in words
