# The state of the r1_wbc controller, published on /r1_wbc/status at 10 Hz.
std_msgs/Header header
string controller_id              # this controller (host and process), to tell two apart on one graph
float64 started_at                # s, wall clock: when it started (of two r1_wbc controllers, the older commands)
bool commanding                   # feedback of torso and arms arrived: commands are being sent
float64 driver_clock_offset       # s, the smallest (arrival - stamp) of recent feedback: the driver's clock behind ours
float64 client_clock_offset       # s, (arrival - stamp) of the latest stamped user target
string[] missing                  # feedback groups not heard from yet
GroupStatus[] groups              # torso, left_arm, right_arm, left_gripper, right_gripper, chassis
ChassisStatus chassis
LoopStatus loop
BatteryStatus battery
string estop                      # the engaged emergency stop and who engaged it ("" released)
uint64 guard_checked              # commands the output guard checked, since start
uint64 guard_corrected            # commands it had to correct (each correction is also logged)
string[] guard_reports            # its latest corrections, in words (newest last)
float64 ik_solve_time             # s, the latest whole-body IK step
float64 min_collision_distance    # m, over the checked collision pairs
string closest_pair
uint64 rejected_count             # commands rejected since start
string[] rejected                 # the latest rejections with their reasons (newest last)
string planner                    # one-shot hand targets: "off" (planning.one_shot_targets false), "no planner" (none
                                  # serves /r1_wbc/check_reach: the live IK takes every target), "ready", or
                                  # "planning left_arm" while a question is out
