# Safety timing for a simulated R1 that shares this computer with the controller (r1-wbc demo, the end-to-end
# tests), merged over configs/r1.yaml. Units: s.
#
# On a real R1 the driver runs on its own and its feedback stops only when something is wrong, so configs/r1.yaml
# holds a group whose feedback is 50 ms old. The simulator is a Python process on the same (here: shared, 2-core)
# computer: a stall of the machine stops its feedback for 50-500 ms and the controller, rightly, holds, damps and
# drops the task's targets; the demo then measures the machine, not the stack. These thresholds let the stack ride
# out such stalls. `r1-wbc demo --strict-timing` runs with the configured ones; tests/test_safety.py checks those
# in closed loop with the simulated plant in-process, where nothing stalls.
safety:
  feedback_timeout: 1.0       # no fresh feedback for this long: hold (configs/r1.yaml: 0.05)
  feedback_lost_timeout: 3.0  # still none: damped hold of the whole stack (configs/r1.yaml: 0.5)
  feedback_max_latency: 0.8   # a message older than this on arrival is not fresh (configs/r1.yaml: 0.3)
