"""Jerk-limited stops of joint groups (Ruckig).

Every way a motion ends other than at its goal must not stop it in one tick: the command's velocity changes by at
most ``a_max·period`` and its acceleration by at most ``j_max·period`` from one tick to the next.
:class:`JointStop` brings the commanded state ``(q, v, a)`` to rest under the group's acceleration and jerk limits
(rad/s², rad/s³). :func:`braking_speed` is the speed from which such a stop
needs no more than a given distance, which keeps a reference approaching a joint limit stoppable before it.
"""

from __future__ import annotations

import math

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from r1_wbc.control.trajectory import MotionSample, TrajectoryError, position_range

AT_REFERENCE = 1e-7     # rad, rad/s: a tracker this close to a reference at rest has arrived
# The stops tried, in order, until one stays inside the limits: the joints together (the group keeps its path),
# each on its own time-optimal stop (a joint that approached its limit as closely as its own stop allows would
# pass it when slowed down to the group's time), then with the jerk limit raised.
STOP_ATTEMPTS = ((Synchronization.Time, 1.0), (Synchronization.No, 1.0), (Synchronization.No, 4.0),
                 (Synchronization.No, 16.0))


def braking_speed(distance: float | np.ndarray, max_acceleration: float | np.ndarray,
                  max_jerk: float | np.ndarray) -> np.ndarray:
    """The largest speed (rad/s) from which a jerk-limited stop, starting at zero acceleration, stays within
    ``distance`` (rad, ≥ 0) under ``max_acceleration`` a and ``max_jerk`` j.

    A stop from speed v along a trapezoidal acceleration profile covers ``d = v²/(2a) + v·a/(2j)`` (an upper bound
    for the triangular profile of small v), so ``v = −a²/(2j) + √(a⁴/(4j²) + 2·a·d)``."""
    d = np.maximum(np.asarray(distance, dtype=float), 0.0)
    a, j = np.asarray(max_acceleration, dtype=float), np.asarray(max_jerk, dtype=float)
    half = a * a / (2.0 * j)
    return -half + np.sqrt(half * half + 2.0 * a * d)


def braking_distance(velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray) -> np.ndarray:
    """The signed distance a jerk-limited stop from ``velocity`` (at zero acceleration) covers, per DoF:
    ``v·|v|/(2a) + v·a/(2j)`` (its profile is symmetric in time, so the mean velocity is v/2 over
    ``|v|/a + a/j``; below ``a²/j`` an over-estimate)."""
    velocity = np.asarray(velocity, dtype=float)
    return velocity * np.abs(velocity) / (2.0 * max_acceleration) + velocity * max_acceleration / (2.0 * max_jerk)


def braking_distance_slope(velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray) -> np.ndarray:
    """``∂d/∂v`` (s) of :func:`braking_distance` ``d``, per DoF: ``|v|/a + a/(2j)``."""
    return np.abs(np.asarray(velocity, dtype=float)) / max_acceleration + max_acceleration / (2.0 * max_jerk)


def stopping_point(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                   max_acceleration: np.ndarray, max_jerk: np.ndarray) -> np.ndarray:
    """Where the time-optimal jerk-limited stop from ``(position, velocity, acceleration)`` comes to rest, per DoF.

    The stop is Ruckig's velocity interface to a target velocity of 0 under ``max_acceleration`` and ``max_jerk``
    (units of the DoF: m or rad, per s, s², s³); the returned position is the end of that trajectory."""
    dofs = len(position)
    inp = InputParameter(dofs)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = np.asarray(position, dtype=float).tolist()
    inp.current_velocity = np.asarray(velocity, dtype=float).tolist()
    inp.current_acceleration = np.asarray(acceleration, dtype=float).tolist()
    inp.target_velocity = [0.0] * dofs
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = [1e3] * dofs  # unused by the velocity interface, but must be valid
    inp.max_acceleration = np.asarray(max_acceleration, dtype=float).tolist()
    inp.max_jerk = np.asarray(max_jerk, dtype=float).tolist()
    trajectory = Trajectory(dofs)
    if Ruckig(dofs).calculate(inp, trajectory) not in (Result.Working, Result.Finished):
        return np.asarray(position, dtype=float).copy()  # no valid stop: stay where it is
    end, _velocity, _acceleration = trajectory.at_time(trajectory.duration)
    return np.array(end, dtype=float)


class JointStop:
    """The time-optimal jerk-limited stop of a joint group from its commanded state to rest (rad, rad/s, rad/s²).

    Ruckig's velocity interface to zero velocity and acceleration, all joints synchronised to come to rest
    together (so the group keeps to its path), sampled at the stop's own time. A stop whose path would leave
    ``[lower, upper]`` is planned again with each joint on its own stop, then with a higher jerk limit
    (:data:`STOP_ATTEMPTS`; the acceleration limit holds): stopping sooner is safer than running into the limit.
    Positions are clipped into the limits as a last resort (:attr:`clipped` says so)."""

    def __init__(self, dofs: int, max_acceleration: np.ndarray, max_jerk: np.ndarray, lower: np.ndarray,
                 upper: np.ndarray) -> None:
        self.dofs = dofs
        self.otg = Ruckig(dofs)
        self.inp = InputParameter(dofs)
        self.inp.control_interface = ControlInterface.Velocity
        self.inp.max_velocity = [1e3] * dofs  # unused by the velocity interface, but must be valid
        self.inp.max_acceleration = np.asarray(max_acceleration, dtype=float).tolist()
        self.max_jerk = np.asarray(max_jerk, dtype=float)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.trajectory = Trajectory(dofs)
        self.time = self.duration = 0.0
        self.active = False
        self.clipped = False
        self.end = np.zeros(dofs)
        self._bounds = (self.lower, self.upper)

    def start(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> float:
        """Plan the stop from ``(position, velocity, acceleration)``; returns its duration (s). Raises
        :class:`TrajectoryError` when Ruckig finds none."""
        position = np.asarray(position, dtype=float)
        self.inp.current_position = position.tolist()
        self.inp.current_velocity = np.asarray(velocity, dtype=float).tolist()
        self.inp.current_acceleration = np.asarray(acceleration, dtype=float).tolist()
        self.inp.target_velocity = [0.0] * self.dofs
        self.inp.target_acceleration = [0.0] * self.dofs
        lower, upper = np.minimum(self.lower, position), np.maximum(self.upper, position)  # no further out
        self._bounds = (lower, upper)
        for synchronization, boost in STOP_ATTEMPTS:
            self.inp.synchronization = synchronization
            self.inp.max_jerk = (boost * self.max_jerk).tolist()
            try:
                result = self.otg.calculate(self.inp, self.trajectory)
            except RuckigError as exc:
                raise TrajectoryError(f"Ruckig failed to plan the stop: {exc}") from None
            if result not in (Result.Working, Result.Finished):
                raise TrajectoryError(f"Ruckig failed to plan the stop: {result.name}")
            low, high = position_range(self.trajectory)
            self.clipped = bool(np.any(low < lower - 1e-9) or np.any(high > upper + 1e-9))
            if not self.clipped:
                break
        self.time, self.duration = 0.0, float(self.trajectory.duration)
        self.end = np.clip(np.array(self.trajectory.at_time(self.duration)[0]), lower, upper)
        self.active = not math.isclose(self.duration, 0.0, abs_tol=1e-12)
        return self.duration

    def step(self, period: float) -> MotionSample:
        """The stop ``period`` s later; at its end at rest (``finished``, and :attr:`active` False)."""
        self.time += period
        if self.time >= self.duration:
            self.active = False
            return MotionSample(self.end.copy(), np.zeros(self.dofs), np.zeros(self.dofs), True)
        position, velocity, acceleration = self.trajectory.at_time(self.time)
        position = np.clip(np.array(position), *self._bounds)
        return MotionSample(position, np.array(velocity), np.array(acceleration), False)
