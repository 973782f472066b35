"""Swerve kinematics: properties over random twists and steering states (hypothesis), and the special cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from r1_wbc.base.swerve import ChassisSpeeds, ModuleCommands, SteeringLimits, SwerveKinematics, SwerveModuleState, fold

KINEMATICS = SwerveKinematics()
LIMITS = SteeringLimits(angle=math.pi / 2, rate=math.pi, max_wheel_speed=2.0, edge_tolerance=0.35)
DT = 0.005
SETTLE = int(math.pi / (LIMITS.rate * DT)) + 2  # ticks to steer through any angle

twists = st.builds(ChassisSpeeds, st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
angles = st.lists(st.floats(-math.pi / 2, math.pi / 2), min_size=3, max_size=3).map(np.array)
# Steering states farther from the edges than the edge tolerance, within which a module may hold a clamped angle.
inner_angles = st.lists(st.floats(-math.pi / 2 + LIMITS.edge_tolerance + 1e-3,
                                  math.pi / 2 - LIMITS.edge_tolerance - 1e-3), min_size=3, max_size=3).map(np.array)


def run(speeds: ChassisSpeeds, current: np.ndarray, ticks: int, targets: np.ndarray | None = None
        ) -> list[ModuleCommands]:
    """``ticks`` ticks of ``speeds`` with steering that follows its commands exactly (measured = last command)."""
    out = []
    for _ in range(ticks):
        modules = KINEMATICS.module_commands(speeds, current, current, LIMITS, DT, targets)
        current, targets = modules.angles, modules.targets
        out.append(modules)
    return out


def delivered(modules: ModuleCommands) -> np.ndarray:
    return KINEMATICS.to_chassis_speeds(modules.angles, modules.speeds)[0].as_array()


@given(twists)
def test_forward_of_inverse_is_the_twist(speeds):
    states = KINEMATICS.to_module_states(speeds)
    twist, residual = KINEMATICS.to_chassis_speeds([s.angle for s in states], [s.speed for s in states])
    np.testing.assert_allclose(twist.as_array(), speeds.as_array(), atol=1e-9)
    assert residual < 1e-9


@settings(max_examples=200)
@given(twists, angles, angles)
@example(ChassisSpeeds(0.0, 1.0, 2.220446049250313e-16), np.zeros(3), np.zeros(3))  # a module at +90° up to rounding
def test_every_command_respects_the_limits(speeds, current, targets):
    modules = KINEMATICS.module_commands(speeds, current, current, LIMITS, DT, targets)
    assert np.all(np.abs(modules.angles) <= LIMITS.angle + 1e-12)
    assert np.all(np.abs(modules.targets) <= LIMITS.angle + 1e-12)
    assert np.all(np.abs(modules.angles - current) <= LIMITS.rate * DT + 1e-12)
    assert np.abs(modules.speeds).max() <= LIMITS.max_wheel_speed + 1e-12


@settings(max_examples=200)
@given(twists, inner_angles)
@example(ChassisSpeeds(0.0, 0.001953125, 0.0078125), np.zeros(3))  # the rear module below the stopped speed
def test_once_settled_the_modules_realise_one_rigid_twist(speeds, start):
    modules = run(speeds, start, SETTLE)[-1]
    twist, residual = KINEMATICS.to_chassis_speeds(modules.angles, modules.speeds)
    expected = speeds.as_array()
    fastest = max(abs(s.speed) for s in KINEMATICS.to_module_states(speeds))
    if fastest > LIMITS.max_wheel_speed:  # desaturated: the same twist, slower by one ratio
        expected = expected * LIMITS.max_wheel_speed / fastest
    if fastest < LIMITS.stopped_speed:
        expected = np.zeros(3)
    np.testing.assert_allclose(twist.as_array(), expected, atol=1e-9)
    assert residual < 1e-9


@settings(max_examples=150)
@given(st.builds(ChassisSpeeds, st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0)),
       st.integers(0, 2), st.floats(0.01, 1.0))
@example(ChassisSpeeds(0.0, 1.0, 2.5), 0, 1.0)  # sideways and turning: the front-left wanted at 114°, from +90°
def test_a_module_that_flips_turns_alone_while_the_others_keep_driving(speeds, flipping, beyond):
    """One module must turn by more than 90° (the others point where they should): it slows, turns and speeds up
    under its own cosine, its set point continuous; the others keep their full wheel speeds all along."""
    wanted = KINEMATICS.module_velocities(speeds)
    magnitude = np.hypot(*wanted.T)
    assume(magnitude.min() > 0.05 and magnitude.max() <= LIMITS.max_wheel_speed)  # no desaturation
    aligned = np.array([fold(SwerveModuleState(math.atan2(vy, vx), m), 0.0, LIMITS).angle
                        for (vx, vy), m in zip(wanted, magnitude)])
    current = aligned.copy()  # the flipping module starts π/2 + a share of |θ| away, on the other side
    current[flipping] -= math.copysign(math.pi / 2 + beyond * abs(aligned[flipping]), aligned[flipping])
    first = KINEMATICS.module_commands(speeds, current, current, LIMITS, DT)
    assume(abs(first.targets[flipping] - current[flipping]) > math.pi / 2)  # not held at an edge instead
    others = np.arange(3) != flipping
    history = run(speeds, current, SETTLE)
    for modules in history:
        np.testing.assert_allclose(np.abs(modules.speeds[others]), magnitude[others], rtol=1e-9)
    flipped = np.array([m.speeds[flipping] for m in history])
    # d/dt (v·(cos θ, sin θ)) ≤ |v|·θ̇: the flipping wheel's set point never jumps.
    assert np.abs(np.diff(flipped)).max() <= magnitude[flipping] * LIMITS.rate * DT * (1 + 1e-9)
    assert abs(flipped[-1]) == pytest.approx(magnitude[flipping], rel=1e-9)


@settings(max_examples=100)
@given(st.floats(0.2, 3.0), st.sampled_from([1.0, -1.0]),
       st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.integers(1, 40)), min_size=5, max_size=30))
@example(0.4, 1.0, [(1.0, 1.0, 10), (-1.0, 1.0, 10), (1.0, -1.0, 10), (-1.0, -1.0, 10)] * 5)
def test_turning_on_the_spot_with_small_corrections_runs_continuously(omega, sign, corrections):
    """Pure rotation puts the rear module at the ±90° edge; translation corrections up to 5 % of |ω| m/s swing its
    direction across that edge: no module turns by 180°, and the delivered yaw rate stays above 80 %."""
    omega *= sign
    scale = 0.05 * abs(omega)
    current = run(ChassisSpeeds(0.0, 0.0, omega), np.zeros(3), SETTLE)[-1]
    angles, targets = current.angles, current.targets
    for cx, cy, ticks in corrections:
        for modules in run(ChassisSpeeds(cx * scale, cy * scale, omega), angles, ticks, targets):
            assert np.abs(modules.targets - targets).max() < math.pi / 2, "a module flipped"
            assert delivered(modules)[2] * sign >= 0.8 * abs(omega)
            angles, targets = modules.angles, modules.targets


def test_desaturation_keeps_the_ratios_between_wheels():
    speeds = ChassisSpeeds(1.5, 0.0, 3.0)
    ideal = np.array([s.speed for s in KINEMATICS.to_module_states(speeds)])
    current = np.array([fold(s, 0.0, LIMITS).angle for s in KINEMATICS.to_module_states(speeds)])
    wheel = np.abs(KINEMATICS.module_commands(speeds, current, current, LIMITS, DT).speeds)
    assert wheel.max() == pytest.approx(2.0)
    np.testing.assert_allclose(wheel / wheel.max(), ideal / ideal.max(), atol=1e-12)


def test_a_stopped_module_keeps_its_angle():
    current = np.array([0.7, -0.3, 1.2])
    modules = KINEMATICS.module_commands(ChassisSpeeds(), current, current, LIMITS, DT)
    np.testing.assert_allclose(modules.angles, current)
    assert np.all(modules.speeds == 0.0)


def test_driving_backwards_reverses_the_wheels_instead_of_turning_them():
    current = np.zeros(3)
    modules = KINEMATICS.module_commands(ChassisSpeeds(-1.0, 0.0, 0.0), current, current, LIMITS, DT)
    np.testing.assert_allclose(modules.angles, 0.0, atol=1e-12)
    np.testing.assert_allclose(modules.speeds, -1.0)


@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_sideways_driving_never_sweeps_a_wheel_through_180_degrees(side):
    rng = np.random.default_rng(3)
    current, targets = np.full(3, side * math.pi / 2), None
    for _ in range(2000):
        # Pure sideways with noise on the direction: the velocity crosses ±90° back and forth.
        noise = rng.normal(0.0, 0.05)
        modules = KINEMATICS.module_commands(ChassisSpeeds(0.5 * math.sin(noise), 0.5, 0.0), current, current,
                                             LIMITS, DT, targets)
        assert np.all(np.abs(modules.angles - side * math.pi / 2) < math.radians(15)), modules.angles
        current, targets = modules.angles, modules.targets


def test_a_module_on_its_way_to_an_edge_is_not_sent_back_when_the_direction_wobbles_across_it():
    # The rear module starts at 0 rad; turning on the spot it must reach an edge; x corrections of ±0.02 m/s put
    # its wanted direction 10° on either side of −90° every 10 ticks.
    current, targets = np.zeros(3), None
    for tick in range(SETTLE):
        correction = 0.02 if (tick // 10) % 2 else -0.02
        modules = KINEMATICS.module_commands(ChassisSpeeds(correction, 0.0, 0.4), current, current, LIMITS, DT,
                                             targets)
        current, targets = modules.angles, modules.targets
    assert abs(abs(current[2]) - math.pi / 2) < math.radians(11)


def test_a_wheel_does_not_push_while_it_turns():
    current = np.zeros(3)
    measured = np.full(3, -math.pi / 2 + 0.1)  # far from the wanted 0 rad
    turning = KINEMATICS.module_commands(ChassisSpeeds(1.0, 0.0, 0.0), current, measured, LIMITS, DT)
    assert np.all(np.abs(turning.speeds) < 0.2)
    aligned = KINEMATICS.module_commands(ChassisSpeeds(1.0, 0.0, 0.0), current, current, LIMITS, DT)
    np.testing.assert_allclose(aligned.speeds, 1.0)


def test_fold_keeps_an_edge_within_the_tolerance_and_flips_beyond_it():
    wanted = SwerveModuleState(math.radians(105.0), 1.0)
    at_edge = fold(wanted, math.radians(89.0), LIMITS)  # at the edge: clamped there, with the cosine of 15°
    assert at_edge.angle == pytest.approx(math.pi / 2) and at_edge.speed == pytest.approx(math.cos(math.radians(15)))
    inside = fold(wanted, math.radians(60.0), LIMITS)  # not at the edge: the exact, reversed realisation
    assert inside.angle == pytest.approx(math.radians(-75.0)) and inside.speed == pytest.approx(-1.0)
    beyond = fold(SwerveModuleState(math.radians(112.0), 1.0), math.radians(90.0), LIMITS)  # 22° > 20°: flips
    assert beyond.angle == pytest.approx(math.radians(-68.0)) and beyond.speed == pytest.approx(-1.0)
