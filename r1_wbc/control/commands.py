"""User commands as values, and their validation before they reach the controller.

The ROS node turns each message or service call into one of these values (:data:`Command`) and queues it; the
control tick applies the queue at its start, so that nothing changes the controller between ticks. A command that
fails validation raises :class:`CommandError` with the reason, and changes nothing. The checks:
finite values, unit quaternions (within 1e-3; an all-zero quaternion means "position only"), known frames,
our joint names, targets inside the operational joint limits, positive speed caps, and an age no older than the
configured maximum (a zero stamp counts as "now", since much existing code leaves stamps empty).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import (BASE_FRAME, GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, ODOM_FRAME, TORSO_FRAME,
                                RobotModel)

QUATERNION_TOLERANCE = 1e-3
MAX_TARGET_DISTANCE = 5.0  # m from the target frame's origin: farther is a malformed target, not one out of reach
TRACKED_FRAMES = (BASE_FRAME, TORSO_FRAME, ODOM_FRAME)  # hand targets in these frames are tracked in them


class CommandError(ValueError):
    """A user command was rejected; the message says what was wrong."""


@dataclass(frozen=True)
class PoseTarget:
    """A hand target: 4×4 pose (m) in ``frame``, the frame it is tracked in (``base_link``; ``torso_link4``,
    where it stays while the torso moves; or ``odom``, where it stays while the base moves), and whether only its
    position counts."""

    arm: str
    pose: np.ndarray
    position_only: bool
    frame: str = BASE_FRAME


@dataclass(frozen=True)
class PoseRequest:
    """A validated hand target as the user gave it: 4×4 pose (m) in ``frame`` (a frame of the model), and whether
    only its position counts. :func:`resolve` fixes it in ``base_link`` at a configuration."""

    arm: str
    frame: str
    pose: np.ndarray
    position_only: bool
    stamp: float = 0.0  # s: the client's stamp on its own clock (0: none); see Supervisor.check_target


@dataclass(frozen=True)
class JointTarget:
    """A joint-space target for a motor group (rad, driver order) with optional per-joint speed caps (rad/s);
    ``note`` says how the command was read where it was not plain (e.g. zero speeds taken as no cap)."""

    group: str
    positions: np.ndarray
    velocity_cap: np.ndarray | None
    note: str = ""
    stamp: float = 0.0  # s: the client's stamp on its own clock (0: none); see Supervisor.check_target


@dataclass(frozen=True)
class PlannedMove:
    """A move the planner found for hand targets: the goal ``positions`` (rad, driver order) of the motor groups that
    move, reached together along one synchronised jerk-limited joint move, after which they hold there with the
    ``targets`` (the hand targets it was planned for) as the hands' targets; ``note`` says how it was planned.
    ``vias``: positions of the same groups that the move passes through first, in order, coming to rest at each
    (the planner's route around self-contact: each piece is a straight joint path it checked)."""

    positions: Mapping[str, np.ndarray]
    targets: tuple[PoseTarget, ...]
    note: str = ""
    vias: tuple[Mapping[str, np.ndarray], ...] = ()


@dataclass(frozen=True)
class TorsoTwist:
    """A velocity of ``torso_link4`` in base_link's axes, in the four directions the torso can move it: forward
    ``vx`` and up ``vz`` (m/s), pitch ``wy`` and yaw ``wz`` (rad/s) (the vendor's ``target_speed_torso``)."""

    vx: float
    vz: float
    wy: float
    wz: float
    stamp: float = 0.0  # s: the client's stamp on its own clock (0: none); see Supervisor.check_target

    def __post_init__(self) -> None:
        values = [self.vx, self.vz, self.wy, self.wz]
        if not all(np.isfinite(values)):
            raise CommandError(f"torso twist {values} has non-finite values")


@dataclass(frozen=True)
class StrokeTarget:
    """Open or close a gripper to ``stroke_mm`` (0 closed … 100 open)."""

    gripper: str
    stroke_mm: float


@dataclass(frozen=True)
class HoldInWorld:
    """Keep ``arm``'s hand where it is in odom while the base moves (``enabled``), or where it is in base_link."""

    arm: str
    enabled: bool


@dataclass(frozen=True)
class BaseFollowsHands:
    """Let hand targets in odom move the base (``enabled``), or keep it where the base commands have it."""

    enabled: bool


@dataclass(frozen=True)
class FreeDrive:
    """Free-drive an arm (``enabled``) or hold it where it is."""

    arm: str
    enabled: bool


@dataclass(frozen=True)
class PayloadChange:
    """A new load in an arm's hand: ``mass`` (kg) at ``com`` (m, gripper link frame)."""

    arm: str
    mass: float
    com: tuple[float, float, float]


@dataclass(frozen=True)
class BaseTwist:
    """A base velocity request in ``base_link``: vx, vy (m/s), omega (rad/s); ``source`` names the topic."""

    vx: float
    vy: float
    omega: float
    source: str


@dataclass(frozen=True)
class BaseAccelerationLimits:
    """Acceleration limits for the base's ramp: m/s², m/s², rad/s² (``/motion_target/chassis_acc_limit``)."""

    ax: float
    ay: float
    ayaw: float


@dataclass(frozen=True)
class BaseBrake:
    """At zero speed, turn the wheels to the locking pattern (``enabled``) or not."""

    enabled: bool


REMOTE_MODE = 2  # ControllerSignal.mode: "remote control (chassis)"; 5 is "host computer control (chassis)"


@dataclass(frozen=True)
class RemoteSignal:
    """One ``/controller`` report: its ``mode`` (:data:`REMOTE_MODE`: the remote controller drives the chassis; 5: the
    host does) and the stick axes as the driver reports them (``left_x_axis`` ... ``right_y_axis``: undocumented
    units; :mod:`r1_wbc.base.remote`)."""

    mode: int
    axes: Mapping[str, float]

    @property
    def active(self) -> bool:
        """Whether the remote controller drives the chassis (mode 2)."""
        return self.mode == REMOTE_MODE


@dataclass(frozen=True)
class EmergencyStop:
    """Engage the emergency stop; ``source`` says who asked."""

    source: str


@dataclass(frozen=True)
class SafetyReset:
    """Release the emergency stop and the driver faults the driver no longer reports."""


@dataclass(frozen=True)
class Retune:
    """A validated configuration that differs from the running one in live keys only (``keys``, dotted paths of
    :data:`r1_wbc.robot.tuning.LIVE`): gains, chassis limits, publishing rates."""

    config: R1Config
    keys: tuple[str, ...]


Command = (PoseRequest | JointTarget | PlannedMove | TorsoTwist | StrokeTarget | FreeDrive | HoldInWorld | PayloadChange
           | BaseTwist | BaseAccelerationLimits | BaseBrake | BaseFollowsHands | RemoteSignal | EmergencyStop
           | SafetyReset | Retune)


def check_age(stamp: float, now: float, max_age: float, what: str) -> None:
    """Reject a command stamped more than ``max_age`` seconds before ``now`` (stamp 0: no stamp, accepted)."""
    if stamp == 0.0:
        return
    age = now - stamp
    if age > max_age:
        raise CommandError(f"{what}: stamp is {age:.3f} s old, older than the allowed {max_age:g} s")


def pose_request(robot: RobotModel, arm: str, frame: str, position: np.ndarray,
                 quaternion_xyzw: np.ndarray, stamp: float = 0.0) -> PoseRequest:
    """A hand target from a pose in ``frame`` (empty: ``torso_link4``); raises :class:`CommandError` when the pose
    is not usable (non-finite, farther than MAX_TARGET_DISTANCE, not a unit quaternion, unknown frame or arm).
    ``stamp``: the client's (s, its clock; 0: none)."""
    what = f"{arm} pose target"
    if arm not in GRIPPER_FRAMES:
        raise CommandError(f"{what}: unknown arm {arm!r}; arms: {', '.join(GRIPPER_FRAMES)}")
    position = np.asarray(position, dtype=float)
    quaternion = np.asarray(quaternion_xyzw, dtype=float)
    if position.shape != (3,) or quaternion.shape != (4,):
        raise CommandError(f"{what}: position needs 3 values and orientation 4, got {position.size} and "
                           f"{quaternion.size}")
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
        raise CommandError(f"{what}: non-finite value in position {position.tolist()} or "
                           f"orientation {quaternion.tolist()}")
    distance = float(np.linalg.norm(position))
    if distance > MAX_TARGET_DISTANCE:
        raise CommandError(f"{what}: position {distance:.6g} m from its frame's origin is out of range (at most "
                           f"{MAX_TARGET_DISTANCE:g} m; the arms reach about 1 m)")
    frame = frame or TORSO_FRAME
    if frame != ODOM_FRAME and not robot.model.existFrame(frame):
        raise CommandError(f"{what}: unknown frame {frame!r} (use {ODOM_FRAME} or a frame of the model, e.g. "
                           f"base_link, {TORSO_FRAME})")
    position_only = not np.any(quaternion)
    if position_only:
        rotation = np.eye(3)
    else:
        norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            raise CommandError(f"{what}: quaternion norm {norm:.6f} is not 1 within {QUATERNION_TOLERANCE:g} "
                               "(all zeros means position only)")
        x, y, z, w = quaternion / norm
        rotation = pin.Quaternion(w, x, y, z).toRotationMatrix()
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, position
    return PoseRequest(arm, frame, pose, position_only, stamp)


def resolve(robot: RobotModel, q: np.ndarray, request: PoseRequest) -> PoseTarget:
    """The frame ``request`` is tracked in: ``torso_link4`` (the vendor's frame for hand targets), ``base_link`` and
    ``odom`` as given; any other frame fixed in ``base_link`` at configuration ``q``, ``T_base_target =
    T_base_frame(q) · T_frame_target`` (a position-only target keeps the identity orientation)."""
    if request.frame in TRACKED_FRAMES:
        return PoseTarget(request.arm, request.pose.copy(), request.position_only, request.frame)
    pose = robot.frame_pose(q, request.frame).homogeneous @ request.pose
    if request.position_only:
        pose[:3, :3] = np.eye(3)
    return PoseTarget(request.arm, pose, request.position_only, BASE_FRAME)


def in_base(robot: RobotModel, q: np.ndarray, target: PoseTarget, base_pose: np.ndarray | None = None) -> np.ndarray:
    """``target``'s pose in ``base_link`` at configuration ``q`` (4×4), with ``base_link`` at ``base_pose`` in odom
    (4×4; needed for a target in odom)."""
    if target.frame == BASE_FRAME:
        return target.pose
    if target.frame == ODOM_FRAME:
        if base_pose is None:
            raise ValueError(f"{target.arm} target in {ODOM_FRAME}: no base pose to express it in base_link")
        return np.linalg.inv(base_pose) @ target.pose
    return robot.frame_pose(q, target.frame).homogeneous @ target.pose


def pose_target(robot: RobotModel, q: np.ndarray, arm: str, frame: str, position: np.ndarray,
                quaternion_xyzw: np.ndarray) -> PoseTarget:
    """A hand target from a pose in ``frame`` (empty: ``torso_link4``), fixed in ``base_link`` at the measured
    configuration ``q``; raises :class:`CommandError` when the pose is not usable."""
    return resolve(robot, q, pose_request(robot, arm, frame, position, quaternion_xyzw))


def joint_target(config: R1Config, group: str, names: list[str], positions: list[float],
                 velocities: list[float], stamp: float = 0.0) -> JointTarget:
    """A joint target for ``group`` from a JointState's fields: ``names`` (empty: driver order), ``positions``
    (rad) and ``velocities`` (empty or all zero: the configured caps; else the per-joint speed cap in rad/s, the
    vendor's meaning); ``stamp``: the client's (s, its clock; 0: none)."""
    if group not in MOTOR_GROUPS:
        raise CommandError(f"unknown group {group!r}")
    joints = GROUP_JOINTS[group]
    what = f"{group} joint target"
    n = len(joints)
    values = np.asarray(positions, dtype=float)
    if values.shape != (n,):
        raise CommandError(f"{what}: {values.size} positions, expected {n} ({', '.join(joints)})")
    caps = np.asarray(velocities, dtype=float) if len(velocities) else None
    if caps is not None and caps.shape != (n,):
        raise CommandError(f"{what}: {caps.size} velocities, expected none or {n}")
    note = ""
    if caps is not None and np.all(caps == 0.0):  # what some clients send for "no cap": the configured caps
        caps, note = None, "velocity all zero: moving at the configured speed caps"
    if names:
        unknown = [name for name in names if name not in joints]
        if unknown or len(set(names)) != n:
            raise CommandError(f"{what}: joint names {list(names)} are not the {n} joints of {group}: "
                               f"{', '.join(joints)}")
        order = [list(names).index(joint) for joint in joints]
        values = values[order]
        caps = caps[order] if caps is not None else None
    if not np.all(np.isfinite(values)):
        raise CommandError(f"{what}: non-finite position in {values.tolist()}")
    if caps is not None and not (np.all(np.isfinite(caps)) and np.all(caps > 0.0)):
        raise CommandError(f"{what}: speed caps must be finite and > 0 rad/s, got {caps.tolist()}")
    limits = config.group(group)
    for i, joint in enumerate(joints):
        if not limits.position_lower[i] <= values[i] <= limits.position_upper[i]:
            raise CommandError(f"{what}: {joint} = {values[i]:.4f} rad is outside "
                               f"[{limits.position_lower[i]}, {limits.position_upper[i]}] rad")
    return JointTarget(group, values, caps, note, stamp)
