# r1_wbc configuration for the Galaxea R1 (model r1_v2_1_0). Units: rad, rad/s, rad/s^2, rad/s^3, Nm, m, kg.
# Every list is per joint in the driver's order (J1..J6 for an arm, J1..J4 for the torso).
# Loading checks ranges and that operational limits lie inside the URDF's (r1-wbc check shows the result).

control_rate_hz: 200          # controller loop rate, 10..1000 Hz
realtime_priority: 50         # SCHED_FIFO priority of the control loop thread, 1..99 (0: normal scheduling); where
                              # the OS refuses it (no root, CAP_SYS_NICE or rtprio limit) the loop runs normally
motor_mode: 0                 # MotorControl.mode sent for the hybrid (kp, kd, t_ff) mode; undocumented by the driver
gravity_feedforward: true     # t_ff = g(q). false only for tests that show what the feedforward does: never on a robot
base_acceleration_feedforward: true  # t_ff with the gravity felt on the accelerating base, g - a_base (a_base: the
                              # base ramp's commanded acceleration); false only for tests that show what it does

topics:
  prefix: ""                  # e.g. "/teleoperation": prepended to every driver topic name
  names: {}                   # override single names, e.g. {control_torso: /my/control_torso}
  chassis_target_type: TwistStamped  # of /motion_target/target_speed_chassis: TwistStamped (the vendor's ROS 2
                              # stacks) or Twist (ROS 1-era bridges); /cmd_vel is always Twist

qos:                          # how our subscriptions and motor command publishers connect
  subscriptions: best_effort  # best_effort connects to best-effort, reliable and transient-local publishers alike
                              # (a reliable subscription never connects to a best-effort publisher)
  commands: reliable          # motor commands: reliable connects to every driver subscription
  depth: 10

clocks:                       # staleness is judged on arrival on our own clock; stamps order messages, and count
  driver_synchronised: true   # for the feedback's latency only if the driver's clock is synchronised with ours (the
                              # driver on this computer; set false for a driver on another one)
  clients_synchronised: false # for a target's age only if the clients' clocks are (workstations often are not)

tilt:                         # the direction of gravity for the feedforward (a ramp, an uneven floor)
  source: imu_chassis         # imu_chassis (its orientation) or upright (the base level)
  imu_rpy: [0.0, 0.0, 0.0]    # rad: the IMU frame's roll-pitch-yaw in base_link (check it on your robot)
  max_tilt: 0.35              # rad from vertical; a reading beyond, or one older than safety.feedback_lost_timeout,
                              # counts as none: the base is taken upright, with a warning
  filter_time: 0.1            # s: first-order filter of the direction used (no jump when the source changes)

# A1 arms. Positions: the A1's documented ranges (J1 +-165, J2 0..180, J3 -190..0, J4 +-165, J5 +-95, J6 +-105 deg),
# tighter than the URDF for J2 and J6. Velocity: vendor caps; acceleration: the vendor's 1.5 x speed rule. Jerk: 10 x
# the acceleration (the vendor's rule gives jerk = acceleration, with which a stop from 1 rad/s takes 0.9 s and
# 0.5 rad, and a hand motion under the Cartesian limits below needs more at the wrist).
# Torque: A1 rated torques (the URDF's efforts are peaks). Gains: the driver document's recommended A1 gains.
left_arm: &arm
  position_lower: [-2.8798, 0.0, -3.3161, -2.8798, -1.6581, -1.8326]
  position_upper: [2.8798, 3.1416, 0.0, 2.8798, 1.6581, 1.8326]
  velocity: [3.0, 3.0, 3.0, 5.0, 5.0, 5.0]
  acceleration: [4.5, 4.5, 4.5, 7.5, 7.5, 7.5]
  jerk: [45.0, 45.0, 45.0, 75.0, 75.0, 75.0]
  torque: [20.0, 20.0, 9.0, 3.0, 3.0, 3.0]
  kp: [140.0, 200.0, 120.0, 20.0, 20.0, 20.0]
  kd: [10.0, 50.0, 5.0, 1.0, 1.0, 0.4]
  free_drive_kd: [3.0, 3.0, 1.5, 0.3, 0.3, 0.1]   # viscous feel in free-drive: a guided arm settles when let go
  rotor_inertia: [0.02, 0.02, 0.015, 0.005, 0.005, 0.003]  # kg*m^2, reflected rotor inertia (estimated; identify it)
right_arm: *arm

# Torso (no published gains). kp: 800 Nm/rad on the lower pitch joints keeps a 10 Nm unmodelled load under
# 13 mrad of error while gravity feedforward carries the upper body (a torso error moves the hands about 1 m per
# rad, so it must be small); 600 on the upper pitch; 300 Nm/rad for the waist yaw, which carries no gravity.
# kd: near critical damping for the upper body's inertia about each joint (about 3-8 kg m^2 for the pitch joints
# in the ready pose, under 1 kg m^2 in yaw). Velocity: the vendor cap of 1.5 rad/s.
torso:
  position_lower: [-1.1345, -2.7925, -1.8326, -3.0543]
  position_upper: [1.8326, 2.5307, 1.5708, 3.0543]
  velocity: [1.5, 1.5, 1.5, 1.5]
  acceleration: [2.25, 2.25, 2.25, 2.25]
  jerk: [22.5, 22.5, 22.5, 22.5]   # 10 x the acceleration, as for the arms
  torque: [100.0, 100.0, 100.0, 100.0]
  kp: [800.0, 800.0, 600.0, 300.0]
  kd: [80.0, 80.0, 60.0, 20.0]
  rotor_inertia: [0.3, 0.3, 0.2, 0.1]   # kg*m^2 (estimated, as the simulated R1's)

chassis:
  max_linear_speed: 1.5       # m/s (documented), norm of the linear velocity
  max_angular_speed: 3.0      # rad/s (documented)
  acceleration_x: 2.5         # m/s^2 (vendor default of /motion_target/chassis_acc_limit)
  acceleration_y: 1.0
  acceleration_yaw: 1.0       # rad/s^2
  jerk_linear: 10.0           # m/s^3
  jerk_angular: 10.0          # rad/s^3
  max_wheel_speed: 2.0        # m/s, linear speed at the wheel rim (inferred, not documented)
  steering_limit: 1.5708      # rad, +-90 deg
  steering_rate: 3.1416       # rad/s
  steering_edge_tolerance: 0.35  # rad (20 deg): a module at +-90 deg keeps that edge while it is wanted up to this
                              # far beyond it (driving with the cosine of the error) rather than turning by 180 deg
  wheel_radius: 0.07          # m (inferred from the mesh, not documented): the wheel triangle's contact points,
                              # and the wheel angles in /joint_states (speed / radius)
  tip_over_safety_factor: 1.5 # the centre of mass's acceleration stays below g*d/h / this (d: its distance to the
                              # nearest side of the wheel triangle, h: its height; from the measured pose), 1..5
  torque_share: 0.9           # of each torso/arm joint's torque limit that gravity and the base's acceleration may
                              # ask for together (the rest is for the joints' own motion): bounds the base's
                              # acceleration in the current pose, (0, 1]
  command_timeout: 0.5        # s without a twist before the base ramps to zero (also without hand targets in odom,
                              # for the base motion they ask for)
  follows_hands: false        # /r1_wbc/base_follows_hands at start: hand targets in odom may move the base
  hands_linear_speed: 0.5     # m/s per axis: the most a hand target asks of the base (the limits above apply too)
  hands_angular_speed: 0.2    # rad/s

ik:                           # whole-body QP IK (placo), weights are dimensionless
  position_weight: 1.0        # hand position task
  orientation_weight: 0.5     # hand orientation task (0: position only for every target)
  torso_posture_weight: 0.0001   # preference for the ready torso pose (small: it must not pull a hand off its target)
  arm_posture_weight: 0.000001   # preference for the ready arm pose (elbows bent, away from singularities)
  torso_motion_weight: 0.5   # cost of moving the torso (per rad^2 per tick): the arms reach first
  base_motion_weight: 2.0    # cost of moving the base for a hand target (per m^2 or rad^2 per tick): the base last
  reach_weight: 0.1          # pull of a hand with a target in odom back within 15 cm of its ready-pose place in
                             # base_link, which the base moves for (while the base follows hands)
  balance_weight: 1.0         # keep the centre of mass (x) where it was when the IK started: the torso folds, not tips
  torso_static_torque_share: 0.7  # the IK refuses steps into poses whose gravity load exceeds this share of a torso
  arm_static_torque_share: 0.9    # (or arm) torque limit (its braking may go 5 % of it beyond): the rest is for motion
  regularization: 0.001       # damping of the joint step (damped least squares): keeps the QP calm near singularities
  continuity_weight: 0.01     # cost of a step's change from the last step's velocity, 0..1: where a constraint leaves
                              # the hand task a flat choice, the QP no longer flips between two solutions each step
  collision_margin: 0.02      # m kept between the listed collision primitives (hard constraint)
  collision_trigger: 0.08     # m below which a pair enters the QP and the approach slows (velocity damper)
  collision_pairs: urdf/collisions.json
  self_collisions: true       # false turns self-collision avoidance off (never on a robot)
  static_loads: true          # false: the QP does not bound static loads (the guard still refuses): benchmarks

cartesian:                    # jerk-limited smoothing of hand targets, per Cartesian axis
  linear_velocity: 0.5        # m/s
  linear_acceleration: 1.0    # m/s^2
  linear_jerk: 5.0            # m/s^3
  angular_velocity: 1.5       # rad/s
  angular_acceleration: 3.0   # rad/s^2
  angular_jerk: 15.0          # rad/s^3
  max_target_age: 0.5         # s: older targets are rejected (a zero stamp counts as now)

gripper:
  stroke_min_mm: 0.0
  stroke_max_mm: 100.0
  stroke_rate_mm_s: 200.0

safety:                       # the supervisor between controller and driver (r1_wbc/safety/); times in s
  feedback_timeout: 0.05      # no fresh feedback for this long: the group holds its last commanded pose (gravity kept)
  feedback_max_latency: 0.3   # a message older than this on arrival (driver stamp, same clock) is not fresh; 0.3 s
                              # lets the simulated R1 lag a loaded machine; on a robot 0.05 is the stricter choice
  feedback_lost_timeout: 0.5  # still stale after this: the whole stack enters a damped hold (never torque off)
  damped_kp_scale: 0.1        # damped hold: kp x this, kd and gravity feedforward kept (the arms have no brakes)
  gain_ramp_time: 0.5         # s for kp to ramp between full and damped (no step in the motor torque)
  stream_timeout: 0.5         # a target stream (targets < this apart) silent for this long brakes to a stop
  foreign_command_quiet: 1.0  # another node published on one of our motor topics: we resume after it has been gone
                              # from the ROS graph this long
  fault_release: reset        # a driver fault the driver no longer reports: released by /r1_wbc/reset (reset), or
  fault_quiet_time: 2.0       # also after this many seconds without an error (quiet)

remote:                       # the robot's remote controller on /controller (mode 2: "remote control (chassis)")
  drive_chassis: true         # mode 2: the base follows the sticks (our limits, ramps, timeout); host twists refused.
                              # false: in mode 2 the base is not commanded (a driver that drives it from the remote)
  # The driver document gives neither the axes' signs nor their ranges: check each on the robot, wheels off the
  # floor, and flip a sign (live: ros2 param set /r1_wbc remote.vx.sign -1) where the base goes the wrong way.
  input_full_scale: 1.0       # an axis' value at full deflection
  input_limit: 1.5            # an axis beyond this x input_full_scale is a misreading: refused (the base times out)
  dead_zone: 0.08             # share of full deflection around centre that drives nothing
  expo: 0.3                   # stick curve y = (1 - expo)*x + expo*x^3: fine control near centre
  vx: {axis: left_y_axis, sign: 1, full_scale: 0.4}       # m/s forward at full deflection (modest on purpose)
  vy: {axis: left_x_axis, sign: -1, full_scale: 0.3}      # m/s to the left
  omega: {axis: right_x_axis, sign: -1, full_scale: 0.6}  # rad/s counter-clockwise

battery:                      # from /hdas/bms (state of charge in %)
  warning_charge: 20.0        # below: a warning, then one every warning_period
  critical_charge: 10.0       # below: new base motion and arm/torso targets refused, moving groups stop smoothly and
                              # hold (never dropped); accepted again once above warning_charge
  warning_period: 60.0        # s
  stale_timeout: 5.0          # s without a report: "stale" in the status (not taken for an empty battery)

planning:                     # one-shot hand targets through the planner (r1-wbc planner), where one is running
  one_shot_targets: true      # a pose target that starts no stream is planned (whole-body goal, one synchronised
                              # joint move there); false: every pose target goes to the live IK at once
  stream_window: 0.5          # s: a pose target differing from one this recent continues a stream (live IK)
  timeout: 5.0                # s to wait for the planner's answer; then the live IK takes the target
  time_budget: 0.0            # s for each search (0: the planner's default, 2 s)

publish:                      # rates (Hz) of what the controller publishes besides its motor commands (every tick)
  gripper_rate_hz: 100.0      # position_control_gripper_* stroke set points
  hand_pose_rate_hz: 50.0     # /motion_control/pose_ee_arm_* (forward kinematics of the feedback)
  odometry_rate_hz: 50.0      # /odom (integrated at every control tick from the latest chassis feedback)
  status_rate_hz: 10.0        # /r1_wbc/status (r1_wbc_msgs/ControllerStatus)
  diagnostics_rate_hz: 1.0    # /diagnostics (DiagnosticArray, for people and generic tools)
  graph_check_period: 0.5     # s between looks at the ROS graph for other publishers of our motor topics
  graph_settle_time: 2.0      # s after start before the motor publishers are created (discovery shows another
                              # controller first; until then the driver keeps its last command), and not before the
                              # driver's feedback publishers have been on the graph for 2 graph checks
  robot_state: true           # /joint_states, /robot_description, /tf, /tf_static (false: another node, e.g. the
                              # vendor's robot_state_publisher, publishes them)
  joint_states_rate_hz: 100.0 # /joint_states (every joint of the model, from the driver feedback)
  tf_rate_hz: 50.0            # /tf: odom -> base_link and every moving link (sent with /joint_states, so at most its rate)

payloads:                     # load held in each hand: mass (kg, 0..5), centre of mass in the gripper link frame (m)
  left_arm: {mass: 0.0, com: [0.0, 0.0, 0.0]}
  right_arm: {mass: 0.0, com: [0.0, 0.0, 0.0]}

# The "ready" pose used by public R1 code: torso bent forward, arms in the neutral pose.
ready_pose:
  torso: [0.7494, -1.5035, -1.1, 0.0]
  left_arm: [1.56, 2.94, -2.54, 0.0, 0.0, 0.0]
  right_arm: [-1.56, 2.94, -2.54, 0.0, 0.0, 0.0]
