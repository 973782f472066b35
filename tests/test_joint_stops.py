"""Jerk-limited stops (r1_wbc/control/tracking.py) and the IK's braking step (r1_wbc/control/step_limits.py):
they end at rest inside the joint limits, under the acceleration and jerk limits, without passing through zero."""

from __future__ import annotations

import numpy as np
import pytest
from ruckig import ControlInterface, InputParameter, Ruckig, Trajectory

from r1_wbc.control.step_limits import braking_acceleration
from r1_wbc.control.tracking import JointStop, stopping_point
from r1_wbc.control.trajectory import position_range

A = np.array([4.5, 4.5])
J = np.array([45.0, 45.0])
LOWER, UPPER = np.array([-3.0, -3.0]), np.array([3.0, 3.0])


def _synchronised_stop_range(position, velocity) -> tuple[np.ndarray, np.ndarray]:
    inp = InputParameter(2)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(position), list(velocity), [0.0] * 2
    inp.target_velocity, inp.target_acceleration = [0.0] * 2, [0.0] * 2
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1e3] * 2, A.tolist(), J.tolist()
    trajectory = Trajectory(2)
    Ruckig(2).calculate(inp, trajectory)
    return position_range(trajectory)


def test_a_joint_that_its_own_stop_keeps_inside_the_range_is_not_stretched_past_it():
    """Joint 0 runs at 3 rad/s towards its limit with just room for its own time-optimal stop; joint 1 runs
    faster, so a stop with both synchronised (the group keeping its path) stretches joint 0's and passes the limit.
    The stop then lets each joint stop on its own, at the configured jerk (no raised jerk limit)."""
    own = stopping_point(np.zeros(1), np.array([3.0]), np.zeros(1), A[:1], J[:1])[0]
    position = np.array([UPPER[0] - own - 1e-3, 0.0])
    velocity = np.array([3.0, -4.0])
    assert _synchronised_stop_range(position, velocity)[1][0] > UPPER[0], "the synchronised stop must pass"
    stop = JointStop(2, A, J, LOWER, UPPER)
    stop.start(position, velocity, np.zeros(2))
    assert not stop.clipped
    samples = []
    while stop.active:
        samples.append(stop.step(0.001))
    positions = np.array([s.position for s in samples])
    accelerations = np.array([s.acceleration for s in samples])
    assert positions[:, 0].max() <= UPPER[0]
    assert np.all(np.abs(np.diff(accelerations, axis=0)) <= J * 0.001 * 1.001)
    assert np.all(samples[-1].velocity == 0.0)


@pytest.mark.parametrize("seed", range(5))
def test_the_braking_step_ends_at_rest_under_the_limits_without_passing_zero(seed):
    """From random moving states within the limits, braking step after step: every step changes the velocity by at
    most a_max·dt and the acceleration by at most j_max·dt, and the motion comes to rest; a joint whose
    deceleration can still be ramped out before zero velocity (``|v| > a²/(2j)``, with a margin for the steps)
    does not pass through zero on the way."""
    rng = np.random.default_rng(seed)
    dt = 0.005
    limit, jerk = np.tile([4.5, 2.25, 7.5], 4), np.tile([45.0, 22.5, 75.0], 4)
    velocity = rng.uniform(-2.0, 2.0, 12)
    acceleration = rng.uniform(-1.0, 1.0, 12) * limit
    velocity[-1], acceleration[-1] = 0.05, -7.5  # decelerating too hard to ramp out before zero
    decelerating = acceleration * velocity < 0.0
    keeps_sign = ~decelerating | (np.abs(velocity) > 1.2 * acceleration ** 2 / (2.0 * jerk) + limit * dt)
    assert not keeps_sign[-1]
    sign = np.sign(velocity)
    for _ in range(1000):
        braking = braking_acceleration(velocity, acceleration, dt, limit, jerk)
        assert np.all(np.abs(braking) <= limit + 1e-9)
        assert np.all(np.abs(braking - acceleration) <= jerk * dt + 1e-9)
        velocity, acceleration = velocity + braking * dt, braking
        assert np.all(velocity[keeps_sign] * sign[keeps_sign] >= -1e-12), "the braking passed through zero"
        if np.all(np.abs(velocity) < 1e-9) and np.all(np.abs(acceleration) < 1e-6):
            break
    else:
        raise AssertionError(f"not at rest after 1000 steps: v {velocity}, a {acceleration}")
