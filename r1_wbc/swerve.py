"""Swerve-drive kinematics of the R1's three steered wheel modules.

Frames follow REP 103: x forward, y left, z up, twist at the ``base_link`` origin. Module ``i`` sits at
``r_i = (x_i, y_i)`` (m) in ``base_link``; a rigid twist ``(v_x, v_y, ω)`` moves it at

    v_i = (v_x − ω·y_i,  v_y + ω·x_i)                                   (m/s)

which the module realises with steering angle ``θ_i = atan2(v_iy, v_ix)`` (rad, about z from x) and linear
wheel speed ``s_i = |v_i|`` (m/s at the rim). Forward kinematics inverts the stacked relation ``A·t = v`` in the
least-squares sense; the residual ``|A·t − v|`` measures how far the modules disagree with one rigid motion
(wheel slip, or modules still steering).
"""

from __future__ import annotations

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
