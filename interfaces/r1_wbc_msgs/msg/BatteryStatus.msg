# The battery as the controller sees it (part of ControllerStatus), from /hdas/bms.
string level                      # ok, low, critical, stale, missing, invalid
bool critical                     # the critical latch: arms, torso and base hold, new motion refused
float64 voltage                   # V, the latest valid report (NaN: none)
float64 current                   # A
float64 charge                    # %, state of charge
float64 age                       # s since that report arrived (inf: none)
string reason                     # why motion is refused ("" when not)
