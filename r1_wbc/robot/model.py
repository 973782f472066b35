"""The R1's kinematic and dynamic model: the URDF loaded with Pinocchio, its joint groups and frames.

A *group* is a set of joints that the driver commands and reports together, in the driver's array order
(``INTERFACE.md`` section 1). The model's own order is Pinocchio's (depth-first over the URDF tree); the
``q_index`` and ``v_index`` of a group map between the two: ``q[model.q_index[g]]`` is group ``g`` in driver
order. The base is fixed (``base_link`` is the root): the chassis moves the whole robot but not its joints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pinocchio as pin

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_URDF = REPO_ROOT / "urdf" / "r1.urdf"

# Joint groups in driver order. Chassis order is [front-left, front-right, rear] = modules 1, 2, 3.
GROUP_JOINTS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "steering": ("steer_motor_joint1", "steer_motor_joint2", "steer_motor_joint3"),
    "wheels": ("wheel_motor_joint1", "wheel_motor_joint2", "wheel_motor_joint3"),
    "torso": ("torso_joint1", "torso_joint2", "torso_joint3", "torso_joint4"),
    "left_arm": tuple(f"left_arm_joint{i}" for i in range(1, 7)),
    "right_arm": tuple(f"right_arm_joint{i}" for i in range(1, 7)),
    "left_gripper": ("left_gripper_finger_joint1", "left_gripper_finger_joint2"),
    "right_gripper": ("right_gripper_finger_joint1", "right_gripper_finger_joint2"),
})

# Groups driven in the force-position hybrid mode (kp, kd, t_ff per joint).
MOTOR_GROUPS: tuple[str, ...] = ("torso", "left_arm", "right_arm")
ARMS: tuple[str, ...] = ("left_arm", "right_arm")

BASE_FRAME = "base_link"
TORSO_FRAME = "torso_link4"
ODOM_FRAME = "odom"  # the world as the controller's odometry knows it (base_link's pose in it: r1_wbc.base.odometry)
GRIPPER_FRAMES: Mapping[str, str] = MappingProxyType({"left_arm": "left_gripper_link",
                                                       "right_arm": "right_gripper_link"})
COMMAND_FRAMES: tuple[str, ...] = (BASE_FRAME, TORSO_FRAME, *GRIPPER_FRAMES.values())


def matrix_quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion ``(x, y, z, w)`` of a rotation matrix (``w ≥ 0``).

    Through ``pin.SE3ToXYZQUAT``, not ``pin.Quaternion(matrix)``: that constructor leaks 80 bytes a call (pinocchio
    3.8.0 with eigenpy 3.12.0 from PyPI: 15 MiB per 200,000 calls), which the controller's 150 hand poses a second
    made 0.7 MiB a minute."""
    x, y, z, w = pin.SE3ToXYZQUAT(pin.SE3(np.asarray(rotation, dtype=float), np.zeros(3)))[3:]
    sign = -1.0 if w < 0.0 else 1.0
    return sign * float(x), sign * float(y), sign * float(z), sign * float(w)


def planar_pose(x: float, y: float, yaw: float) -> np.ndarray:
    """The 4×4 of a planar pose: a rotation by ``yaw`` (rad) about z and ``(x, y, 0)`` (m)."""
    cos, sin = math.cos(yaw), math.sin(yaw)
    return np.array([[cos, -sin, 0.0, x], [sin, cos, 0.0, y], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


class ModelError(ValueError):
    """The URDF cannot serve as an R1 model (missing joint or frame, unreadable file)."""


@dataclass(frozen=True)
class JointLimits:
    """URDF limits of a group's joints, in driver order: positions (rad or m), velocities, efforts (Nm or N)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class RobotModel:
    """The R1 loaded from a URDF: Pinocchio model and data, groups, frames and limits.

    ``q`` has Pinocchio's layout (``nq`` entries: a continuous wheel joint takes two, cos and sin),
    ``v`` has ``nv`` entries. Group accessors work in driver order and in radians (wheels: rotation angle).
    """

    def __init__(self, urdf_path: Path | str = DEFAULT_URDF) -> None:
        self.urdf_path = Path(urdf_path)
        if not self.urdf_path.is_file():
            raise ModelError(f"URDF not found: {self.urdf_path}")
        try:
            self.model: pin.Model = pin.buildModelFromUrdf(str(self.urdf_path))
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"{self.urdf_path}: Pinocchio cannot load it: {exc}") from exc
        self.data: pin.Data = self.model.createData()
        missing = [j for joints in GROUP_JOINTS.values() for j in joints if not self.model.existJointName(j)]
        if missing:
            raise ModelError(f"{self.urdf_path}: joints missing from the model: {', '.join(missing)}")
        absent = [f for f in COMMAND_FRAMES if not self.model.existFrame(f)]
        if absent:
            raise ModelError(f"{self.urdf_path}: frames missing from the model: {', '.join(absent)}")

        self.joint_ids = {name: self.model.getJointId(name) for joints in GROUP_JOINTS.values() for name in joints}
        self.q_index: dict[str, np.ndarray] = {}
        self.v_index: dict[str, np.ndarray] = {}
        for group, joints in GROUP_JOINTS.items():
            self.q_index[group] = np.array([self.model.idx_qs[self.joint_ids[j]] for j in joints])
            self.v_index[group] = np.array([self.model.idx_vs[self.joint_ids[j]] for j in joints])
        self.frame_ids = {name: self.model.getFrameId(name) for name in COMMAND_FRAMES}
        self.total_mass = float(sum(inertia.mass for inertia in self.model.inertias))

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    def group_size(self, group: str) -> int:
        return len(GROUP_JOINTS[group])

    def limits(self, group: str) -> JointLimits:
        """URDF limits of ``group`` in driver order (continuous joints: ±inf positions)."""
        v_idx = self.v_index[group]
        if group == "wheels":
            n = len(v_idx)
            return JointLimits(np.full(n, -np.inf), np.full(n, np.inf),
                               self.model.velocityLimit[v_idx].copy(), self.model.effortLimit[v_idx].copy())
        q_idx = self.q_index[group]
        return JointLimits(self.model.lowerPositionLimit[q_idx].copy(), self.model.upperPositionLimit[q_idx].copy(),
                           self.model.velocityLimit[v_idx].copy(), self.model.effortLimit[v_idx].copy())

    def neutral(self) -> np.ndarray:
        """The zero configuration (every joint angle 0), in Pinocchio layout."""
        return pin.neutral(self.model)

    def get_group(self, q: np.ndarray, group: str) -> np.ndarray:
        """Positions of ``group`` in driver order, read from a Pinocchio configuration ``q``."""
        if group == "wheels":
            idx = self.q_index[group]
            return np.arctan2(q[idx + 1], q[idx])
        return q[self.q_index[group]].copy()

    def set_group(self, q: np.ndarray, group: str, positions: np.ndarray) -> None:
        """Write ``positions`` (driver order) of ``group`` into the Pinocchio configuration ``q`` in place."""
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (self.group_size(group),):
            raise ValueError(f"{group}: expected {self.group_size(group)} positions, got shape {positions.shape}")
        idx = self.q_index[group]
        if group == "wheels":
            q[idx], q[idx + 1] = np.cos(positions), np.sin(positions)
        else:
            q[idx] = positions

    def configuration(self, positions: Mapping[str, np.ndarray]) -> np.ndarray:
        """A Pinocchio configuration with the given groups set and every other joint at 0."""
        q = self.neutral()
        for group, values in positions.items():
            self.set_group(q, group, values)
        return q

    def frame_pose(self, q: np.ndarray, frame: str, reference: str = BASE_FRAME) -> pin.SE3:
        """Pose of ``frame`` expressed in ``reference`` at configuration ``q`` (metres, rotation matrix)."""
        return self.frame_poses(q, [frame], reference)[frame]

    def frame_poses(self, q: np.ndarray, frames: list[str], reference: str = BASE_FRAME) -> dict[str, pin.SE3]:
        """Poses of several ``frames`` in ``reference`` at ``q``, from one forward-kinematics pass."""
        for name in (*frames, reference):
            if not self.model.existFrame(name):
                raise ModelError(f"unknown frame {name!r}")
        pin.framesForwardKinematics(self.model, self.data, q)
        world_reference = self.data.oMf[self.model.getFrameId(reference)]
        return {name: world_reference.actInv(self.data.oMf[self.model.getFrameId(name)]) for name in frames}

    def frame_jacobian(self, q: np.ndarray, frame: str) -> np.ndarray:
        """The 6 × nv Jacobian of ``frame`` at ``q``: its linear (m/s) and angular (rad/s) velocity in base_link's
        axes, at the frame's origin, per joint velocity (the base is the model's fixed root)."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.model.getFrameId(frame),
                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
