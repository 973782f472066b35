"""Odometry of the swerve base: the pose of ``base_link`` in ``odom`` integrated from the measured modules."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from r1_wbc.base.swerve import ChassisSpeeds
from r1_wbc.robot.model import planar_pose

MAX_GAP = 0.1  # s: a longer gap in the feedback is not integrated as motion


@dataclass
class Odometry:
    """Pose of ``base_link`` in ``odom`` (m, rad) and its twist in the base frame, integrated from feedback.

    Each sample's twist is held from the previous stamp to its own (midpoint heading):
    ``x += (vx·cos ψ_m − vy·sin ψ_m)·Δt``, ``y += (vx·sin ψ_m + vy·cos ψ_m)·Δt``, ``ψ += ω·Δt`` with
    ``ψ_m = ψ + ω·Δt/2`` and ``Δt`` at most :data:`MAX_GAP`."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    twist: ChassisSpeeds = field(default_factory=ChassisSpeeds)
    slip: float = 0.0        # m/s: residual of the least-squares twist
    stamp: float | None = None

    def pose(self) -> np.ndarray:
        """``base_link``'s pose in ``odom`` (4×4, m)."""
        return planar_pose(self.x, self.y, self.yaw)

    def predicted(self, age: float) -> np.ndarray:
        """``base_link``'s pose in ``odom`` (4×4, m) ``age`` s after the latest sample's stamp, its twist held (at
        most :data:`MAX_GAP`): where the base stands now, when the latest feedback is ``age`` s old. A control tick
        takes the base from here, so that a target held in odom does not step with the feedback's arrival (two
        samples in one tick, none in the next)."""
        return planar_pose(*self._advanced(self.twist, min(max(age, 0.0), MAX_GAP)))

    def _advanced(self, twist: ChassisSpeeds, dt: float) -> tuple[float, float, float]:
        """The pose (x, y, yaw) ``dt`` s on under ``twist`` (midpoint heading)."""
        heading = self.yaw + 0.5 * twist.omega * dt
        return (self.x + (twist.vx * math.cos(heading) - twist.vy * math.sin(heading)) * dt,
                self.y + (twist.vx * math.sin(heading) + twist.vy * math.cos(heading)) * dt,
                math.remainder(self.yaw + twist.omega * dt, math.tau))

    def integrate(self, twist: ChassisSpeeds, stamp: float, slip: float = 0.0) -> None:
        """Advance to ``stamp`` (s) under ``twist``, held since the previous stamp."""
        if self.stamp is not None and stamp > self.stamp:
            self.x, self.y, self.yaw = self._advanced(twist, min(stamp - self.stamp, MAX_GAP))
        self.twist = twist
        self.slip = slip
        self.stamp = stamp
