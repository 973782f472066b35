"""Core value types exchanged between the ROS codec and the controller: measured feedback and motor commands.

All arrays are in driver order for their group. Angles in rad, angular speeds in rad/s, torques in Nm,
chassis wheel speeds in m/s (linear, at the rim), gripper stroke in mm, stamps in seconds (ROS time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from r1_wbc.robot.model import RobotModel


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


@dataclass
class ChassisCommand:
    """Swerve modules' set points [front-left, front-right, rear]: steering angles (rad), wheel speeds (m/s)."""

    steering: np.ndarray
    wheel_speed: np.ndarray


@dataclass(frozen=True)
class BatteryReading:
    """One battery report (``/hdas/bms``): voltage (V), current (A), state of charge (%), and when it arrived (s,
    the controller's monotonic clock)."""

    voltage: float
    current: float
    charge: float
    received: float


@dataclass(frozen=True)
class ImuReading:
    """The chassis IMU's orientation: the rotation of its frame in the world (3×3), and when it arrived (s, the
    controller's monotonic clock)."""

    rotation: np.ndarray
    received: float


@dataclass
class StatusReport:
    """A driver group's error report: error code per joint name (0 entries means no error)."""

    group: str
    errors: dict[str, int] = field(default_factory=dict)
    stamp: float = 0.0


FEEDBACK_GROUPS: tuple[str, ...] = ("torso", "left_arm", "right_arm", "left_gripper", "right_gripper", "chassis")


class RobotState:
    """The latest measured state of every group, assembled into the model's configuration.

    ``q`` (Pinocchio layout) and ``v`` are allocated once and rewritten by :meth:`assemble`. Gripper fingers
    are at half the stroke each (m); steering angles and wheel rotations come from the chassis feedback.

    For each feedback group (:data:`FEEDBACK_GROUPS`): ``received`` is when its latest message arrived (s, on the
    controller's monotonic clock) and ``latency`` how long after its driver stamp it arrived (s, wall clock against
    the stamp; 0 without a stamp). ``driver_errors`` holds the error codes each group's driver status reports now
    (joint name → code; empty: no error). ``battery`` is the latest battery report and ``imu`` the chassis IMU's
    latest orientation (None: none yet).
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.joints: dict[str, JointFeedback] = {}
        self.stroke_mm: dict[str, float] = {}
        self.chassis: ChassisFeedback | None = None
        self.received: dict[str, float] = {}
        self.latency: dict[str, float] = {}
        self.driver_errors: dict[str, dict[str, int]] = {}
        self.battery: BatteryReading | None = None
        self.imu: ImuReading | None = None
        self.q = robot.neutral()
        self.v = np.zeros(robot.nv)

    def update_joints(self, group: str, feedback: JointFeedback, received: float, latency: float = 0.0) -> bool:
        """Keep ``feedback`` as the group's latest, unless it is older (by stamp) than the one held; returns
        whether it was kept (a delayed message arriving after a newer one must not move the state back)."""
        held = self.joints.get(group)
        if held is not None and feedback.stamp < held.stamp:
            return False
        self.joints[group] = feedback
        self.received[group], self.latency[group] = received, latency
        return True

    def update_stroke(self, gripper: str, stroke_mm: float, received: float, latency: float = 0.0) -> None:
        self.stroke_mm[gripper] = stroke_mm
        self.received[gripper], self.latency[gripper] = received, latency

    def update_chassis(self, feedback: ChassisFeedback, received: float, latency: float = 0.0) -> bool:
        """As :meth:`update_joints`, for the chassis modules."""
        if self.chassis is not None and feedback.stamp < self.chassis.stamp:
            return False
        self.chassis = feedback
        self.received["chassis"], self.latency["chassis"] = received, latency
        return True

    def update_driver_status(self, group: str, errors: dict[str, int]) -> None:
        """The error codes the driver reports for ``group`` now (replacing the previous report)."""
        self.driver_errors[group] = dict(errors)

    def missing(self) -> list[str]:
        """Groups from which no feedback has arrived yet."""
        return [group for group in FEEDBACK_GROUPS if group not in self.received]

    def assemble(self) -> None:
        """Write the latest feedback of every group into ``q`` and ``v``."""
        for group, feedback in self.joints.items():
            self.robot.set_group(self.q, group, feedback.position)
            self.v[self.robot.v_index[group]] = feedback.velocity
        for gripper, stroke in self.stroke_mm.items():
            self.robot.set_group(self.q, gripper, np.full(2, stroke / 2000.0))
        if self.chassis is not None:
            self.robot.set_group(self.q, "steering", self.chassis.steering)

    def position(self, group: str) -> np.ndarray:
        """Measured positions of a motor group (driver order, rad)."""
        return self.joints[group].position
