"""Directives: what the safety supervisor allows a group to do this tick. The controller and the chassis obey them.

Control flows one way: the supervisor *decides* (from the measured state, the time, the driver's error codes and the
ROS graph) and hands each group a :class:`Directive`; the controller and the chassis *act* on it and return
commands. Neither reaches into the other.

Actions, per group (torso, arms, grippers, chassis):

- ``RUN``: follow the user's commands.
- ``PAUSE`` (a transient reason, e.g. stale feedback): stand still at the commanded ``p_des`` (``v_des`` = 0), keep
  the motion and its target; back to ``RUN``, the motion resumes, re-planned from rest. The base ramps to zero.
- ``STOP`` (a latched reason: e-stop, driver fault): end the motion, hold where commanded; back to ``RUN``,
  ``p_des`` moves from the held pose to the measured one along a jerk-limited move (the group may have sagged).
- ``YIELD`` (another node commands the group): send nothing; back from it, hold the measured pose.
- ``FOLLOW`` (the driver reports the group's motors disabled): ``p_des`` follows the measured pose (``v_des`` = 0),
  so that nothing jumps when the driver enables them; back to ``RUN``, hold where the group is.

``damped``: hold with ``kp`` ramped down to ``damped_kp_scale``·kp over ``gain_ramp_time`` (kd and gravity kept:
the arms have no brakes, torque is never removed). ``brake``: end the current motion along its jerk-limited stop
(a silent target stream), this tick. ``refuse``: the reason new targets are refused ("" accepts them).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum


class Action(str, Enum):
    RUN = "run"
    PAUSE = "pause"
    STOP = "stop"
    YIELD = "yield"
    FOLLOW = "follow"


@dataclass(frozen=True)
class Directive:
    """What one group may do this tick (see the module docstring)."""

    action: Action = Action.RUN
    damped: bool = False
    brake: bool = False
    refuse: str = ""
    reason: str = ""

    @property
    def running(self) -> bool:
        return self.action == Action.RUN


RUN = Directive()
Directives = Mapping[str, Directive]
