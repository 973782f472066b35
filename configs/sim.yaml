# The simulated R1 (r1-wbc sim). Units: s, Hz, rad, Nm, Nm*s/rad, kg*m^2, mm.
physics_step: 0.001           # s, MuJoCo step (1 ms)

# Start-up pose; each group is held there (as on its stand) until the first command for it arrives.
initial_pose:                 # default: the "ready" pose of INTERFACE.md section 5
  torso: [0.7494, -1.5035, -1.1, 0.0]
  left_arm: [1.56, 2.94, -2.54, 0.0, 0.0, 0.0]
  right_arm: [-1.56, 2.94, -2.54, 0.0, 0.0, 0.0]
initial_stroke_mm: 0.0        # gripper stroke at start, 0..100 mm
gripper_speed_mm_s: 100.0     # stroke speed of the gripper's own position control

# Passive joint properties (not published by the vendor; plausible figures for geared motors).
torso:
  damping: [2.0, 2.0, 2.0, 1.0]          # Nm*s/rad, viscous
  friction: [0.5, 0.5, 0.5, 0.3]         # Nm, Coulomb
  armature: [0.3, 0.3, 0.2, 0.1]         # kg*m^2, reflected rotor inertia
arm:
  damping: [0.1, 0.1, 0.05, 0.02, 0.02, 0.01]
  friction: [0.1, 0.1, 0.05, 0.02, 0.02, 0.01]
  armature: [0.02, 0.02, 0.015, 0.005, 0.005, 0.003]

chassis:
  steering_rate: 3.1416       # rad/s
  steering_limit: 1.5708      # rad
  wheel_time_constant: 0.05   # s
  wheel_radius: 0.07          # m
  remote_ignores_host: false  # /controller mode 2: false, the host's chassis commands are executed (the driver only
                              # reports the sticks); true, ignored (a driver that drives the base from the remote)

publish:                      # the simulated driver's feedback (topic keys as in configs/r1.yaml topics)
  joint_rate_hz: 500          # arm, torso, gripper, chassis feedback (a public client puts the driver above 400 Hz)
  imu_rate_hz: 200
  status_rate_hz: 10          # /hdas/feedback_status_*
  bms_rate_hz: 1
  controller_rate_hz: 50      # /controller
  topic_rates: {}             # one topic's own rate, e.g. {feedback_gripper_left: 100}
  base_pose_rate_hz: 200      # /sim/base_pose (test API)
  reliability: reliable       # QoS of every driver topic: reliable or best_effort
  clock_offset: 0.0           # s added to every driver stamp (3.0: the driver's clock 3 s ahead of ours)
  missing: []                 # topic keys the driver does not publish at all, e.g. [feedback_gripper_left]
  disabled_until_commanded: false  # status lists a group's joints as code 1 "disabled" until its first command
  delay: 0.0                  # s added to every feedback message
  position_noise: 0.0         # rad, standard deviation
  velocity_noise: 0.0         # rad/s

battery:
  capacity_wh: 1000.0
  initial_charge: 95.0        # %
  full_voltage: 54.6          # V
  empty_voltage: 42.0
  idle_power_w: 80.0
  internal_resistance: 0.05   # ohm

floor_tilt: [0.0, 0.0]        # rad, roll and pitch of the floor (within ±0.35): gravity and both IMUs tilt with it
seed: 0                       # noise generator
