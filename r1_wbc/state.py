"""Core value types exchanged between the ROS codec and the controller: measured feedback and motor commands.

All arrays are in driver order for their group. Angles in rad, angular speeds in rad/s, torques in Nm,
chassis wheel speeds in m/s (linear, at the rim), gripper stroke in mm, stamps in seconds (ROS time).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class JointFeedback:
    """Measured state of one joint group: positions (rad), velocities (rad/s), efforts (Nm), stamp (s)."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    stamp: float


@dataclass
class ChassisFeedback:
    """Measured swerve modules [front-left, front-right, rear]: steering angles (rad), wheel speeds (m/s)."""

    steering: np.ndarray
    wheel_speed: np.ndarray
    stamp: float


@dataclass
class MotorCommand:
    """One hybrid-mode command for a group: each motor tracks ``kp·(p_des − p) + kd·(v_des − v) + t_ff``.

    p_des in rad, v_des in rad/s, kp in Nm/rad, kd in Nm·s/rad, t_ff in Nm. ``mode`` is passed through to
    ``MotorControl.mode`` unchanged.
    """

    p_des: np.ndarray
    v_des: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    t_ff: np.ndarray
    mode: int = 0

    def __post_init__(self) -> None:
        n = len(self.p_des)
        for name in ("v_des", "kp", "kd", "t_ff"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"MotorCommand.{name} has {len(getattr(self, name))} entries, p_des has {n}")

    def copy(self) -> "MotorCommand":
        return MotorCommand(self.p_des.copy(), self.v_des.copy(), self.kp.copy(), self.kd.copy(),
                            self.t_ff.copy(), self.mode)


@dataclass
class ChassisCommand:
    """Swerve modules' set points [front-left, front-right, rear]: steering angles (rad), wheel speeds (m/s)."""

    steering: np.ndarray
    wheel_speed: np.ndarray


@dataclass
class StatusReport:
    """A driver group's error report: error code per joint name (0 entries means no error)."""

    group: str
    errors: dict[str, int] = field(default_factory=dict)
    stamp: float = 0.0
