"""Swerve kinematics: properties over random twists and steering states (hypothesis), and the special cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from r1_wbc.base.swerve import ChassisSpeeds, SteeringLimits, SwerveKinematics, SwerveModuleState, fold

KINEMATICS = SwerveKinematics()
LIMITS = SteeringLimits(angle=math.pi / 2, rate=math.pi, max_wheel_speed=2.0)
DT = 0.005

twists = st.builds(ChassisSpeeds, st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
angles = st.lists(st.floats(-math.pi / 2, math.pi / 2), min_size=3, max_size=3).map(np.array)
# Steering states away from the edges of the range, where the hysteresis may hold a clamped angle on purpose.
inner_angles = st.lists(st.floats(-math.pi / 2 + LIMITS.hysteresis, math.pi / 2 - LIMITS.hysteresis),
                        min_size=3, max_size=3).map(np.array)


@given(twists)
def test_forward_of_inverse_is_the_twist(speeds):
    states = KINEMATICS.to_module_states(speeds)
    twist, residual = KINEMATICS.to_chassis_speeds([s.angle for s in states], [s.speed for s in states])
    np.testing.assert_allclose(twist.as_array(), speeds.as_array(), atol=1e-9)
    assert residual < 1e-9


@settings(max_examples=200)
@given(twists, angles)
@example(ChassisSpeeds(0.0, 1.0, 2.220446049250313e-16), np.zeros(3))  # a module at +90° up to rounding
def test_every_command_respects_the_limits(speeds, current):
    states = KINEMATICS.module_commands(speeds, current, current, LIMITS, DT)
    commanded = np.array([s.angle for s in states])
    assert np.all(np.abs(commanded) <= LIMITS.angle + 1e-12)
    assert np.all(np.abs(commanded - current) <= LIMITS.rate * DT + 1e-12)
    assert max(abs(s.speed) for s in states) <= LIMITS.max_wheel_speed + 1e-12


@settings(max_examples=200)
@given(twists, inner_angles)
@example(ChassisSpeeds(0.0, 0.001953125, 0.0078125), np.zeros(3))  # the rear module below the stopped speed
def test_once_settled_the_modules_realise_one_rigid_twist(speeds, start):
    current = start.copy()
    for _ in range(int(math.pi / (LIMITS.rate * DT)) + 2):  # long enough to steer through any angle
        states = KINEMATICS.module_commands(speeds, current, current, LIMITS, DT)
        current = np.array([s.angle for s in states])
    wheel = np.array([s.speed for s in states])
    twist, residual = KINEMATICS.to_chassis_speeds(current, wheel)
    expected = speeds.as_array()
    fastest = max(abs(s.speed) for s in KINEMATICS.to_module_states(speeds))
    if fastest > LIMITS.max_wheel_speed:  # desaturated: the same twist, slower by one ratio
        expected = expected * LIMITS.max_wheel_speed / fastest
    if fastest < LIMITS.stopped_speed:
        expected = np.zeros(3)
    np.testing.assert_allclose(twist.as_array(), expected, atol=1e-9)
    assert residual < 1e-9


def test_desaturation_keeps_the_ratios_between_wheels():
    speeds = ChassisSpeeds(1.5, 0.0, 3.0)
    ideal = np.array([s.speed for s in KINEMATICS.to_module_states(speeds)])
    current = np.array([fold(s, 0.0, LIMITS).angle for s in KINEMATICS.to_module_states(speeds)])
    states = KINEMATICS.module_commands(speeds, current, current, LIMITS, DT)
    wheel = np.abs([s.speed for s in states])
    assert wheel.max() == pytest.approx(2.0)
    np.testing.assert_allclose(wheel / wheel.max(), ideal / ideal.max(), atol=1e-12)


def test_a_stopped_module_keeps_its_angle():
    current = np.array([0.7, -0.3, 1.2])
    states = KINEMATICS.module_commands(ChassisSpeeds(), current, current, LIMITS, DT)
    np.testing.assert_allclose([s.angle for s in states], current)
    assert all(s.speed == 0.0 for s in states)


def test_driving_backwards_reverses_the_wheels_instead_of_turning_them():
    current = np.zeros(3)
    states = KINEMATICS.module_commands(ChassisSpeeds(-1.0, 0.0, 0.0), current, current, LIMITS, DT)
    np.testing.assert_allclose([s.angle for s in states], 0.0, atol=1e-12)
    np.testing.assert_allclose([s.speed for s in states], -1.0)


@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_sideways_driving_never_sweeps_a_wheel_through_180_degrees(side):
    rng = np.random.default_rng(3)
    current = np.full(3, side * math.pi / 2)
    for _ in range(2000):
        # Pure sideways with noise on the direction: the velocity crosses ±90° back and forth.
        noise = rng.normal(0.0, 0.05)
        speeds = ChassisSpeeds(0.5 * math.sin(noise), 0.5, 0.0)
        states = KINEMATICS.module_commands(speeds, current, current, LIMITS, DT)
        new = np.array([s.angle for s in states])
        assert np.all(np.abs(new - side * math.pi / 2) < math.radians(15)), new
        current = new


def test_a_wheel_does_not_push_while_it_turns():
    current = np.zeros(3)
    measured = np.full(3, -math.pi / 2 + 0.1)  # far from the wanted 0 rad
    states = KINEMATICS.module_commands(ChassisSpeeds(1.0, 0.0, 0.0), current, measured, LIMITS, DT)
    assert all(abs(s.speed) < 0.2 for s in states)
    aligned = KINEMATICS.module_commands(ChassisSpeeds(1.0, 0.0, 0.0), current, current, LIMITS, DT)
    assert all(s.speed == pytest.approx(1.0) for s in aligned)


def test_fold_prefers_the_realisation_nearest_the_current_angle():
    wanted = SwerveModuleState(math.radians(95.0), 1.0)
    near_plus = fold(wanted, math.radians(89.0), LIMITS)
    assert near_plus.angle == pytest.approx(math.pi / 2) and near_plus.speed == pytest.approx(math.cos(math.radians(5)))
    near_minus = fold(wanted, math.radians(60.0), LIMITS)  # not at the edge: the exact, reversed realisation
    assert near_minus.angle == pytest.approx(math.radians(-85.0)) and near_minus.speed == pytest.approx(-1.0)
