"""Stick driving: the robot's remote controller (``/controller``, mode 2) as a base twist.

Each twist component ``c`` of (vx, vy, ω) follows one stick axis (``remote.vx.axis`` ...; configs/r1.yaml):

- normalise: ``x = sign · a / a_full``, ``a`` the axis as reported, ``a_full`` = ``remote.input_full_scale``; an
  axis beyond ``input_limit · a_full`` (or not finite) is a misreading and the whole report is refused; ``x`` is
  clipped into [−1, 1];
- dead zone ``d`` (share of full deflection): ``u = max(|x| − d, 0) / (1 − d)``, so that the curve starts at 0
  where the dead zone ends;
- expo ``e``: ``y = (1 − e)·u + e·u³`` (fine control near centre, full speed at full deflection);
- ``c = sgn(x) · y · c_full``, ``c_full`` = the component's ``full_scale`` (m/s, m/s, rad/s).

The twist then takes the chassis path of every other twist (:mod:`r1_wbc.base.chassis`). The driver document gives
neither the axes' signs nor their ranges, so both are configuration, and live parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from r1_wbc.control.commands import CommandError
from r1_wbc.robot.config import RemoteConfig, StickAxis

TWIST_AXES = ("vx", "vy", "omega")


def stick_curve(x: float, dead_zone: float, expo: float) -> float:
    """The shaped deflection ``sgn(x)·((1 − e)·u + e·u³)``, ``u = max(|x| − d, 0)/(1 − d)``, for ``x`` in [−1, 1]."""
    u = max(abs(x) - dead_zone, 0.0) / (1.0 - dead_zone)
    return math.copysign((1.0 - expo) * u + expo * u**3, x)


def stick_twist(axes: Mapping[str, float], config: RemoteConfig) -> np.ndarray:
    """The base twist (vx m/s, vy m/s, ω rad/s in base_link) that the stick ``axes`` (field name → value as
    reported) ask for. Raises :class:`CommandError` (nothing is driven) for a missing, non-finite or out-of-range
    axis."""
    twist = np.zeros(3)
    for index, name in enumerate(TWIST_AXES):
        stick: StickAxis = getattr(config, name)
        raw = axes.get(stick.axis)
        if raw is None:
            raise CommandError(f"/controller report has no {stick.axis} (remote.{name}.axis)")
        limit = config.input_limit * config.input_full_scale
        if not math.isfinite(raw) or abs(raw) > limit:
            raise CommandError(f"/controller {stick.axis} = {raw} is outside ±{limit:g} (remote.input_limit × "
                               "remote.input_full_scale): sticks ignored")
        x = min(max(stick.sign * raw / config.input_full_scale, -1.0), 1.0)
        twist[index] = stick_curve(x, config.dead_zone, config.expo) * stick.full_scale
    return twist
