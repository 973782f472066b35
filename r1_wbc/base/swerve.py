"""Swerve-drive kinematics of the R1's three steered wheel modules.

Frames follow REP 103: x forward, y left, z up, twist at the ``base_link`` origin. Module ``i`` sits at
``r_i = (x_i, y_i)`` (m) in ``base_link``; a rigid twist ``(v_x, v_y, ω)`` moves it at

    v_i = (v_x − ω·y_i,  v_y + ω·x_i)                                   (m/s)

which the module realises with steering angle ``θ_i = atan2(v_iy, v_ix)`` (rad, about z from x) and linear
wheel speed ``s_i = |v_i|`` (m/s at the rim). Forward kinematics inverts the stacked relation ``A·t = v`` in the
least-squares sense; the residual ``|A·t − v|`` measures how far the modules disagree with one rigid motion
(wheel slip, or modules still steering).

The R1's steering turns only ±90°, so :meth:`SwerveKinematics.module_commands` works in small steps a reader can
check one at a time:

- :func:`fold` picks each module's steering target: of the two realisations of a wheel velocity, (θ, s) and
  (θ ± π, −s), the one inside the range; but a module at an edge of its range keeps that edge while the wanted
  direction is at most ``edge_tolerance`` beyond it (a small, bounded angle error) instead of turning through 180°
  to the other edge. Pure rotation puts the rear module exactly at −90° (ω > 0): small translation corrections move
  its direction back and forth across that edge, and without the tolerance each crossing is a 180° re-steer.
- the steering rate is limited (``rate`` rad/s);
- :func:`wheel_speeds`: each wheel drives the component of its wanted velocity along the direction it *measurably*
  points, ``s_i = v_i · (cos θ_i, sin θ_i)``: a wheel at its target drives at full speed, one still turning pushes
  only as much as its heading allows (``|v_i|·cos`` of its error, negative past 90°), so a module that flips slows,
  turns and speeds up under its own cosine while the others keep driving; the set point is continuous in the twist
  and the measured angle;
- :func:`desaturate`: when a wheel would exceed the maximum speed, all wheels slow by the same ratio.

The twist the modules deliver is the forward kinematics of their set points (equal to the requested twist once they
point where they should; less while one of them turns).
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
class ModuleCommands:
    """Set points of every module for one tick: steering ``angles`` (rad, rate-limited), wheel ``speeds`` (m/s),
    and the steering ``targets`` (rad) the angles turn towards (the next tick's ``targets``)."""

    angles: np.ndarray
    speeds: np.ndarray
    targets: np.ndarray


@dataclass(frozen=True)
class SteeringLimits:
    """Steering range ±``angle`` (rad), ``rate`` (rad/s), maximum wheel speed (m/s), and the switching rules:
    ``edge_tolerance`` (rad), how far beyond an edge a module at that edge may be wanted before it turns to the
    other realisation; ``stopped_speed`` (m/s) below which a module keeps its angle."""

    angle: float = math.pi / 2
    rate: float = math.pi
    max_wheel_speed: float = 2.0
    edge_tolerance: float = math.radians(20.0)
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
                        limits: SteeringLimits, dt: float, targets: np.ndarray | None = None) -> ModuleCommands:
        """Module set points for ``speeds`` within the R1's steering limits, for one control period ``dt`` (s).

        ``current``: the steering angles commanded last tick (rad), from which the rate limit counts;
        ``measured``: the measured steering angles (rad), along which each wheel drives (:func:`wheel_speeds`);
        ``targets``: the steering targets of last tick (rad; None: ``current``), near which :func:`fold` chooses,
        so that a module on its way to one edge is not sent back to the other when its wanted direction wobbles
        across the edge.
        """
        current = np.asarray(current, dtype=float)
        targets = current if targets is None else np.asarray(targets, dtype=float)
        velocities = self.module_velocities(speeds)
        magnitudes = np.hypot(velocities[:, 0], velocities[:, 1])
        # The base stops or moves as a whole: while any module moves, every module steers to its own direction
        # (one that kept its angle because its own speed is small would break the rigid twist).
        moving_base = bool(magnitudes.max() >= limits.stopped_speed)
        stopped_speed = DIRECTION_UNDEFINED if moving_base else limits.stopped_speed
        chosen = np.array([fold(SwerveModuleState(math.atan2(vy, vx), float(speed)), float(target), limits,
                                stopped_speed).angle if speed >= stopped_speed else float(angle)
                           for (vx, vy), speed, target, angle in zip(velocities, magnitudes, targets, current)])
        step = limits.rate * dt
        angles = np.clip(np.clip(chosen, current - step, current + step), -limits.angle, limits.angle)
        wheel = np.where(magnitudes >= stopped_speed, wheel_speeds(velocities, measured), 0.0)
        return ModuleCommands(angles, desaturate(wheel, limits), chosen)


AT_EDGE = 1e-9  # rad: an angle this close to an edge is at the edge (θ = π/2 + 2e-16 is not beyond it)
DIRECTION_UNDEFINED = 1e-9  # m/s: below this a module's velocity has no direction (it sits at the rotation centre)


def fold(state: SwerveModuleState, reference: float, limits: SteeringLimits,
         stopped_speed: float | None = None) -> SwerveModuleState:
    """Fold a desired module state into ±``limits.angle`` near the ``reference`` steering angle (rad: the target
    the module turns towards, or its current angle).

    The two realisations of a wheel velocity are (θ, s) and (θ ± π, −s); each is clamped into the range, its speed
    scaled by the cosine of the clamp error ε. A realisation is admissible when it lies inside (ε = 0), or when
    ε ≤ ``limits.edge_tolerance`` and ``reference`` is within that tolerance of the edge it is clamped to (a module at
    an edge keeps it rather than turning through 180°); of the admissible ones, the least ``|θ − reference| + ε``
    wins (with a range narrower than ±90° and neither admissible: the least ε). A module slower than
    ``stopped_speed`` (default ``limits.stopped_speed``) keeps ``reference``.
    """
    if abs(state.speed) < (limits.stopped_speed if stopped_speed is None else stopped_speed):
        return SwerveModuleState(reference, 0.0)
    best: tuple[bool, float, SwerveModuleState] | None = None
    for angle, speed in ((state.angle, state.speed), (_wrap(state.angle + math.pi), -state.speed)):
        clamped = min(max(angle, -limits.angle), limits.angle)
        error = abs(angle - clamped)
        if error < AT_EDGE:  # at the edge up to rounding: exact, not clamped
            error = 0.0
        admissible = error == 0.0 or (error <= limits.edge_tolerance
                                      and abs(clamped - reference) <= limits.edge_tolerance)
        rank = (not admissible, (abs(clamped - reference) + error) if admissible else error)
        if best is None or rank < best[:2]:
            best = (*rank, SwerveModuleState(clamped, speed * math.cos(error)))
    assert best is not None
    return best[2]


def wheel_speeds(velocities: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """Each wheel's speed (m/s) for wanted module velocities (n × 2, m/s) with the wheels pointing at ``headings``
    (rad): the component along the heading, ``s_i = v_ix·cos θ_i + v_iy·sin θ_i`` = ``|v_i|·cos(φ_i − θ_i)``."""
    headings = np.asarray(headings, dtype=float)
    return velocities[:, 0] * np.cos(headings) + velocities[:, 1] * np.sin(headings)


def desaturate(speeds: np.ndarray, limits: SteeringLimits) -> np.ndarray:
    """``speeds`` (m/s), all slowed by one ratio when the fastest exceeds ``limits.max_wheel_speed``."""
    fastest = float(np.abs(speeds).max())
    if fastest > limits.max_wheel_speed:
        return speeds * (limits.max_wheel_speed / fastest)
    return speeds


def _wrap(angle: float) -> float:
    """``angle`` wrapped into (−π, π]."""
    return math.atan2(math.sin(angle), math.cos(angle))
