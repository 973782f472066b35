"""The direction of gravity in ``base_link`` for the feedforward: from the chassis IMU, or a base taken upright.

With ``R_wi`` the chassis IMU's orientation (its frame in the world) and ``R_bi`` its mounting in ``base_link``
(``tilt.imu_rpy``), the base's orientation is ``R_wb = R_wi·R_biᵀ`` and gravity in ``base_link`` is

    g_b = R_wbᵀ·(0, 0, −g)        (m/s², g the model's 9.81)

whose angle from ``−z`` is the base's tilt. The direction used, ``ĝ``, follows the reading through a first-order
filter of time constant ``τ = tilt.filter_time``: ``ĝ ← ĝ + (1 − e^(−T/τ))·(g_b − ĝ)`` each tick of ``T`` s, rescaled to
``|g|``. Without a usable reading (none, older than ``safety.feedback_lost_timeout``, or tilted beyond
``tilt.max_tilt``) ``g_b`` is the upright ``(0, 0, −g)``, so a lost IMU moves the feedforward back to level smoothly.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from r1_wbc.control.events import Event, Level
from r1_wbc.control.state import ImuReading
from r1_wbc.robot.config import TiltConfig


class GravityDirection:
    """The gravity vector (m/s², ``base_link``) the feedforward uses, and why (:attr:`source`)."""

    def __init__(self, config: TiltConfig, lost_timeout: float, gravity: float) -> None:
        self.config = config
        self.lost_timeout = lost_timeout
        self.upright = np.array([0.0, 0.0, -gravity])
        self.gravity = float(gravity)  # |g|, m/s²
        self.mount = pin.rpy.rpyToMatrix(*config.imu_rpy)  # R_bi
        self.vector = self.upright.copy()
        self.source = "upright" if config.source == "upright" else "upright (no chassis IMU reading yet)"

    def update(self, imu: ImuReading | None, now: float, period: float) -> Event | None:
        """Take the latest IMU reading at ``now`` (s, monotonic), ``period`` s after the last tick; returns an event
        when the source changes (the IMU taken, or given up and why)."""
        measured, source, detail = self._measured(imu, now)
        if self.config.filter_time > 0.0:
            share = 1.0 - math.exp(-period / self.config.filter_time)
            vector = self.vector
            vector += share * (measured - vector)
            vector *= self.gravity / math.sqrt(float(vector @ vector))
        else:
            self.vector[:] = measured
        if source == self.source:
            return None
        self.source = source
        if source == "imu_chassis":
            return Event(Level.INFO, "tilt", f"feedforward from the chassis IMU: {detail}")
        return Event(Level.WARNING, "tilt", f"feedforward for a base taken {source}: {detail}")

    def _measured(self, imu: ImuReading | None, now: float) -> tuple[np.ndarray, str, str]:
        """``g_b`` now, the source (one of a few fixed names) and the detail of this reading."""
        if self.config.source == "upright":
            return self.upright, "upright", "configured"
        if imu is None:
            return self.upright, "upright (no chassis IMU reading yet)", "none has arrived"
        age = now - imu.received
        if age > self.lost_timeout:
            return self.upright, "upright (the chassis IMU silent)", f"its latest reading is {age:.2f} s old"
        gravity = self.mount @ (imu.rotation.T @ self.upright)  # (R_wi·R_biᵀ)ᵀ·g = R_bi·R_wiᵀ·g
        tilt = math.acos(min(1.0, max(-1.0, -float(gravity[2]) / self.gravity)))  # g_b·g_up / |g|², g_up = (0, 0, −g)
        if tilt > self.config.max_tilt:
            return self.upright, "upright (the chassis IMU beyond tilt.max_tilt)", (
                f"it reads a tilt of {math.degrees(tilt):.1f}°, beyond {math.degrees(self.config.max_tilt):.1f}°")
        return gravity, "imu_chassis", f"base tilted {math.degrees(tilt):.1f}°"
