"""Feedforward torques from the rigid-body model: gravity and inverse dynamics, with hand payloads.

With the base fixed, the joint torques that hold configuration ``q`` still are ``g(q) = ∂V/∂q`` (Nm), and the
torques that realise acceleration ``a`` at velocity ``v`` are ``τ = M(q)·a + C(q, v)·v + g(q)`` (recursive
Newton-Euler). Both depend on the whole configuration: the torso's pose changes what the arms carry.

A payload is a point mass ``m`` (kg) at ``c`` (m, gripper link frame) added to the gripper link's body, so both
``g`` and the inverse dynamics include it. Model and data are allocated once; calls compute in place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, RobotModel


@dataclass(frozen=True)
class Payload:
    """A load held in a hand: ``mass`` (kg) at ``com`` (m, in the gripper link frame)."""

    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass) and 0.0 <= self.mass <= 5.0):
            raise ValueError(f"payload mass {self.mass} kg is outside [0, 5] kg (A1 maximum payload)")
        if len(self.com) != 3 or not all(np.isfinite(c) and abs(c) <= 0.5 for c in self.com):
            raise ValueError(f"payload com {self.com} must be 3 finite coordinates within ±0.5 m")


class RigidBodyDynamics:
    """Gravity and inverse-dynamics torques of the R1 with payloads, on a private copy of the model.

    ``rotor_inertia`` (kg·m² per joint, per motor group) is the motors' reflected inertia: it adds to the
    diagonal of M(q), so the acceleration feedforward carries the rotors too (gravity is unaffected).

    ``torque_limits`` maps each motor group (torso, left_arm, right_arm) to its limits (Nm, driver order);
    :meth:`group_torques` clamps into them and reports every clamp.
    """

    def __init__(self, robot: RobotModel, torque_limits: dict[str, np.ndarray],
                 rotor_inertia: dict[str, np.ndarray] | None = None) -> None:
        self.robot = robot
        self.model = robot.model.copy()
        for group, inertia in (rotor_inertia or {}).items():
            self.model.armature[robot.v_index[group]] = inertia  # adds to M(q)'s diagonal: M·a sees the rotors
        self.data = self.model.createData()
        self._base_inertias = {arm: self.model.inertias[self._gripper_joint(arm)].copy() for arm in GRIPPER_FRAMES}
        self.payloads = {arm: Payload() for arm in GRIPPER_FRAMES}
        self.torque_limits = {g: np.asarray(torque_limits[g], dtype=float) for g in MOTOR_GROUPS}
        # The motor groups' velocity indices, limits and joint names in one row each (group_torques clamps at once)
        self._motor_index = np.concatenate([robot.v_index[g] for g in MOTOR_GROUPS])
        self._motor_limit = np.concatenate([self.torque_limits[g] for g in MOTOR_GROUPS])
        self._motor_joints = [joint for g in MOTOR_GROUPS for joint in GROUP_JOINTS[g]]
        sizes = np.cumsum([0] + [len(GROUP_JOINTS[g]) for g in MOTOR_GROUPS])
        self._motor_parts = {g: slice(int(a), int(b)) for g, a, b in zip(MOTOR_GROUPS, sizes[:-1], sizes[1:])}
        self._rest = np.zeros(self.model.nv)  # v = a = 0: the static torques

    @classmethod
    def from_config(cls, robot: RobotModel, config: R1Config) -> RigidBodyDynamics:
        """The configured robot's: its torque limits, rotor inertias and the payloads its hands hold at start."""
        dynamics = cls(robot, {g: config.group(g).array("torque") for g in MOTOR_GROUPS},
                       {g: config.group(g).array("rotor_inertia") for g in MOTOR_GROUPS
                        if config.group(g).rotor_inertia})
        for arm, payload in config.payloads.items():
            dynamics.set_payload(arm, Payload(payload.mass, tuple(payload.com)))
        return dynamics

    def _gripper_joint(self, arm: str) -> int:
        return self.model.frames[self.model.getFrameId(GRIPPER_FRAMES[arm])].parentJoint

    def set_payload(self, arm: str, payload: Payload) -> None:
        """Carry ``payload`` in the hand of ``arm`` (replacing the previous one)."""
        if arm not in GRIPPER_FRAMES:
            raise ValueError(f"unknown arm {arm!r}; arms: {', '.join(GRIPPER_FRAMES)}")
        frame = self.model.frames[self.model.getFrameId(GRIPPER_FRAMES[arm])]
        point = pin.Inertia(payload.mass, frame.placement.act(np.asarray(payload.com, dtype=float)),
                            np.zeros((3, 3)))
        self.model.inertias[frame.parentJoint] = self._base_inertias[arm] + point
        self.payloads[arm] = payload

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q): joint torques (Nm, or N for prismatic joints) that hold ``q`` against gravity; ``nv`` entries."""
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) (kg·m², the rotors' inertia on its diagonal): ``nv × nv``, symmetric."""
        upper = pin.crba(self.model, self.data, q)
        return np.triu(upper) + np.triu(upper, 1).T

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                         felt_gravity: np.ndarray | None = None) -> np.ndarray:
        """τ = M(q)·a + C(q, v)·v + g'(q) (Nm); ``v`` in rad/s, ``a`` in rad/s², ``nv`` entries each. ``g'`` is the
        gravity torque of ``felt_gravity`` (m/s², base_link): the gravity felt in the base's frame, ``R_wbᵀ·g − a_base``
        for a base tilted by ``R_wb`` whose origin accelerates at ``a_base`` (the inertial force of a translating
        frame); none: an upright base at rest, ``(0, 0, −9.81)``."""
        if felt_gravity is None:
            return pin.rnea(self.model, self.data, q, v, a)
        gravity = self.model.gravity.linear.copy()
        self.model.gravity.linear = np.asarray(felt_gravity, dtype=float)
        try:
            return pin.rnea(self.model, self.data, q, v, a)
        finally:
            self.model.gravity.linear = gravity

    def static_torques(self, q: np.ndarray, base_acceleration: np.ndarray | None = None) -> np.ndarray:
        """g'(q) (Nm): the torques that hold ``q`` still in ``base_link`` while its origin accelerates at
        ``base_acceleration`` (m/s², base_link; none: at rest), :meth:`inverse_dynamics` at ``v = a = 0``."""
        felt = None if base_acceleration is None else self.model.gravity.linear - np.asarray(base_acceleration, float)
        return self.inverse_dynamics(q, self._rest, self._rest, felt)

    def group_torques(self, tau: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, tuple[float, float]]]:
        """Split a full torque vector into motor groups (driver order), clamped to the torque limits; also returns
        the joints whose torque exceeded its limit: joint name → (requested, sent) torque in Nm."""
        requested = tau[self._motor_index]
        sent = np.clip(requested, -self._motor_limit, self._motor_limit)
        clamped = {self._motor_joints[i]: (float(requested[i]), float(sent[i]))
                   for i in np.flatnonzero(sent != requested)}
        return {group: sent[part] for group, part in self._motor_parts.items()}, clamped
