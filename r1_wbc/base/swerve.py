"""Swerve-drive kinematics of the R1's three steered wheel modules.

Frames follow REP 103: x forward, y left, z up, twist at the ``base_link`` origin. Module ``i`` sits at
``r_i = (x_i, y_i)`` (m) in ``base_link``; a rigid twist ``(v_x, v_y, ω)`` moves it at

    v_i = (v_x − ω·y_i,  v_y + ω·x_i)                                   (m/s)

which the module realises with steering angle ``θ_i = atan2(v_iy, v_ix)`` (rad, about z from x) and linear
wheel speed ``s_i = |v_i|`` (m/s at the rim). Forward kinematics inverts the stacked relation ``A·t = v`` in the
least-squares sense; the residual ``|A·t − v|`` measures how far the modules disagree with one rigid motion
(wheel slip, or modules still steering).

The R1's steering turns only ±90°, so :meth:`SwerveKinematics.module_commands` folds every angle into that range
by reversing the wheel (θ ± π, −s), picks between the two foldings the one nearest the current steering angle
with hysteresis (a module driving sideways, at ±90°, never sweeps through 180° on noise), keeps the current angle
when the base barely moves, limits the steering rate, scales each wheel by the cosine of its steering error (a
wheel does not push while turning) and by one common factor for every wheel (so that while the modules turn the
wheel speeds keep the proportions of one rigid twist), and desaturates: when a wheel would exceed the maximum
speed, all wheels slow by the same ratio.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Module positions in base_link (m): front-left, front-right, rear (INTERFACE.md section 5).
R1_MODULE_POSITIONS = ((0.21516, 0.28), (0.21516, -0.28), (-0.28084, 0.0))


@dataclass(frozen=True)
class ChassisSpeeds:
    """A planar twist of ``base_link``: ``vx``, ``vy`` (m/s, base frame) and ``omega`` (rad/s, about z)."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.omega])


@dataclass(frozen=True)
class SwerveModuleState:
    """One module's set point or measurement: steering ``angle`` (rad) and linear wheel ``speed`` (m/s)."""

    angle: float
    speed: float


@dataclass(frozen=True)
class SteeringLimits:
    """Steering range ±``angle`` (rad), ``rate`` (rad/s), maximum wheel speed (m/s), and the switching rules:
    ``hysteresis`` (rad) of the fold choice, ``stopped_speed`` (m/s) below which a module keeps its angle."""

    angle: float = math.pi / 2
    rate: float = math.pi
    max_wheel_speed: float = 2.0
    hysteresis: float = math.radians(10.0)
    stopped_speed: float = 1e-3


class SwerveKinematics:
    """Inverse and forward kinematics for modules at ``positions`` ((x, y) in m, in ``base_link``)."""

    def __init__(self, positions: tuple[tuple[float, float], ...] = R1_MODULE_POSITIONS) -> None:
        self.positions = np.asarray(positions, dtype=float)
        if self.positions.ndim != 2 or self.positions.shape[1] != 2 or len(self.positions) < 2:
            raise ValueError(f"module positions must be two or more (x, y) pairs, got {positions!r}")
        n = len(self.positions)
        # Rows 2i, 2i+1: module i's x and y velocity as a linear function of (vx, vy, omega).
        self._a = np.zeros((2 * n, 3))
        self._a[0::2, 0] = 1.0
        self._a[1::2, 1] = 1.0
        self._a[0::2, 2] = -self.positions[:, 1]
        self._a[1::2, 2] = self.positions[:, 0]
        self._a_pinv = np.linalg.pinv(self._a)

    @property
    def count(self) -> int:
        return len(self.positions)

    def module_velocities(self, speeds: ChassisSpeeds) -> np.ndarray:
        """Each module's velocity vector (n × 2, m/s, base frame) under the rigid twist ``speeds``."""
        return (self._a @ speeds.as_array()).reshape(-1, 2)

    def to_module_states(self, speeds: ChassisSpeeds) -> list[SwerveModuleState]:
        """Inverse kinematics without steering limits: angle of each module velocity and its magnitude."""
        return [SwerveModuleState(float(np.arctan2(vy, vx)), float(np.hypot(vx, vy)))
                for vx, vy in self.module_velocities(speeds)]

    def to_chassis_speeds(self, angles: np.ndarray, speeds: np.ndarray) -> tuple[ChassisSpeeds, float]:
        """Forward kinematics: the least-squares twist from module ``angles`` (rad) and ``speeds`` (m/s),
        and the residual norm (m/s) of the module velocities against that twist."""
        angles = np.asarray(angles, dtype=float)
        speeds = np.asarray(speeds, dtype=float)
        v = np.empty(2 * len(angles))
        v[0::2] = speeds * np.cos(angles)
        v[1::2] = speeds * np.sin(angles)
        twist = self._a_pinv @ v
        residual = float(np.linalg.norm(self._a @ twist - v))
        return ChassisSpeeds(float(twist[0]), float(twist[1]), float(twist[2])), residual

    def module_commands(self, speeds: ChassisSpeeds, current: np.ndarray, measured: np.ndarray,
                        limits: SteeringLimits, dt: float) -> list[SwerveModuleState]:
        """Module set points for ``speeds`` within the R1's steering limits, for one control period ``dt`` (s).

        ``current``: the steering angles commanded last tick (rad), from which the rate limit counts;
        ``measured``: the measured steering angles (rad), against which each wheel's cosine scaling counts.
        """
        states = self.to_module_states(speeds)
        # The base stops or moves as a whole: while any module moves, every module steers to its own direction
        # (one that kept its angle because its own speed is small would break the rigid twist).
        moving_base = max(abs(state.speed) for state in states) >= limits.stopped_speed
        targets = [fold(state, float(angle), limits, DIRECTION_UNDEFINED if moving_base else limits.stopped_speed)
                   for state, angle in zip(states, current)]
        step = limits.rate * dt
        angles = np.array([min(max(t.angle, a - step, -limits.angle), a + step, limits.angle)
                           for t, a in zip(targets, current)])
        speeds_out = np.array([t.speed for t in targets])
        alignment = np.clip(np.cos(np.array([t.angle for t in targets]) - np.asarray(measured, float)), 0.0, 1.0)
        moving = np.abs(speeds_out) > 0.0
        common = float(alignment[moving].min()) if np.any(moving) else 1.0
        speeds_out = speeds_out * common
        fastest = float(np.abs(speeds_out).max())
        if fastest > limits.max_wheel_speed:
            speeds_out *= limits.max_wheel_speed / fastest
        return [SwerveModuleState(float(a), float(s)) for a, s in zip(angles, speeds_out)]


EDGE_TOLERANCE = 1e-9  # rad
DIRECTION_UNDEFINED = 1e-9  # m/s: below this a module's velocity has no direction (it sits at the rotation centre)


def fold(state: SwerveModuleState, current: float, limits: SteeringLimits,
         stopped_speed: float | None = None) -> SwerveModuleState:
    """Fold a desired module state into ±``limits.angle`` near the ``current`` steering angle.

    The two realisations of a wheel velocity are (θ, s) and (θ ± π, −s); one always lies within ±90°. A module
    already at an edge of its range keeps it while the wanted angle is less than the hysteresis beyond that edge
    (clamped, its speed scaled by the cosine of the clamp), rather than sweeping through 180° to the other edge;
    otherwise the exact realisation inside the range nearest ``current`` wins. A module slower than
    ``stopped_speed`` (default ``limits.stopped_speed``) keeps ``current``.
    """
    if abs(state.speed) < (limits.stopped_speed if stopped_speed is None else stopped_speed):
        return SwerveModuleState(current, 0.0)
    best: tuple[float, SwerveModuleState] | None = None
    for angle, speed in ((state.angle, state.speed), (_wrap(state.angle + math.pi), -state.speed)):
        clamped = min(max(angle, -limits.angle), limits.angle)
        error = abs(angle - clamped)
        if error < EDGE_TOLERANCE:  # at the edge up to rounding (θ = π/2 + 2e-16): exact, not clamped
            error = 0.0
        if error > 0.0 and (error > limits.hysteresis or abs(clamped - current) > limits.hysteresis):
            continue
        cost = abs(clamped - current) + (0.0 if error == 0.0 else limits.hysteresis)
        if best is None or cost < best[0]:
            best = (cost, SwerveModuleState(clamped, speed * math.cos(error)))
    assert best is not None  # one of θ, θ ± π always lies within ±π/2
    return best[1]


def _wrap(angle: float) -> float:
    """``angle`` wrapped into (−π, π]."""
    return math.atan2(math.sin(angle), math.cos(angle))
