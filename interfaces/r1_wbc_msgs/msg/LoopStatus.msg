# Timing of the control loop over its latest window of ticks (part of ControllerStatus). Times in s.
float64 rate_hz                   # achieved: (ticks in the window - 1) / time from the first to the last
float64 target_rate_hz            # configured
float64 tick_p50                  # compute time of a tick: median
float64 tick_p99
float64 tick_max
float64 gap_p99                   # time between the starts of consecutive ticks
float64 gap_max
float64 late_share                # share of the window's gaps longer than 1.5 periods
uint64 ticks                      # since start
uint64 late_ticks                 # since start: ticks that started more than 1.5 periods after the one before
uint64 missed_deadlines           # since start: deadlines passed without a tick (counted, never caught up)
