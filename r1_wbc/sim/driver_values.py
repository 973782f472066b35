"""What crosses the simulated driver's boundary, as values: the commands it takes and the readings it reports.

The simulator's own types, independent of the controller's: the plant takes :class:`MotorTarget` and
:class:`ModuleTargets` and reports :class:`JointReadings` and :class:`ModuleReadings`;
:mod:`r1_wbc.sim.driver_messages` turns driver messages into these and back. Arrays are in driver order
(``INTERFACE.md`` section 1): angles in rad, joint speeds in rad/s, torques in Nm, wheel speeds in m/s (linear, at
the rim), stamps in s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotorTarget:
    """One force-position hybrid command for a motor group: each motor applies
    ``τ = kp·(p_des − p) + kd·(v_des − v) + t_ff`` (Nm), with p_des in rad, v_des in rad/s, kp in Nm/rad,
    kd in Nm·s/rad and t_ff in Nm, one entry per motor. ``mode`` is the message's mode byte, kept as sent."""

    p_des: np.ndarray
    v_des: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    t_ff: np.ndarray
    mode: int = 0

    def __post_init__(self) -> None:
        sizes = {key: len(getattr(self, key)) for key in ("p_des", "v_des", "kp", "kd", "t_ff")}
        if len(set(sizes.values())) != 1:
            raise ValueError(f"MotorTarget arrays differ in length: {sizes}")


@dataclass(frozen=True)
class ModuleTargets:
    """Set points of the three swerve modules [front-left, front-right, rear]: steering angles (rad) and linear
    wheel speeds (m/s)."""

    steering: np.ndarray
    wheel_speed: np.ndarray


@dataclass(frozen=True)
class JointReadings:
    """What the driver measures of a motor group: positions (rad), velocities (rad/s), torques (Nm), at ``stamp``
    (s)."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    stamp: float


@dataclass(frozen=True)
class ModuleReadings:
    """What the driver measures of the swerve modules [front-left, front-right, rear]: steering angles (rad) and
    linear wheel speeds (m/s), at ``stamp`` (s)."""

    steering: np.ndarray
    wheel_speed: np.ndarray
    stamp: float
