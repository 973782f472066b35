"""Tip-over margin of the R1 on its three wheels: how much horizontal acceleration the current pose stands.

The robot stands on the triangle of its three wheel contact points ``p_i`` (the wheel centres, from the measured
configuration, one wheel radius below). With its centre of mass ``c`` at height ``h`` above that floor, a horizontal
acceleration ``a`` of the centre of mass moves the zero-moment point to ``c_xy − (h/g)·a``; the robot tips when that
point leaves the triangle. With ``d`` the distance of ``c_xy`` to the nearest side, every ``|a| < g·d/h`` keeps it
inside, whatever the direction; the margin is that divided by a safety factor ``k``:

    a_max = g·d / (k·h)                                                        (m/s²)

The centre of mass comes from Pinocchio on the measured configuration (torso and arm poses move it), payloads held in
the hands included. At the ready pose it is 0.61 m above the floor and 0.136 m behind the front side: g·d/h = 2.2 m/s².

While the base holds a twist ``(v, ω)`` (base frame), the centre of mass at ``r`` (its horizontal position in
``base_link``) moves at ``v + ω × r`` and accelerates at ``ω × (v + ω × r)``, bounded by
:func:`centripetal_acceleration`.

The motors bound the acceleration too (:class:`TorqueLimits`): an accelerating base loads the upper body like a
tilted gravity, ``g' = g − a``. The static joint torques are linear in it, ``τ(a) = τ_g + a_x·T_x + a_y·T_y`` with
``T_x = τ(e_x) − τ_g`` (per unit of base acceleration along x, from the rigid-body model with the payloads), so
``|τ_i(a)| ≤ |τ_g,i| + |a|·|(T_x,i, T_y,i)|`` in every direction, and each torso and arm joint keeps within the
share ``s`` of its torque limit ``τ_max,i`` for

    |a| ≤ min_i (s·τ_max,i − |τ_g,i|) / |(T_x,i, T_y,i)|                          (m/s², 0 where gravity alone
                                                                                  exceeds the share)

At the ready pose torso joint 1 carries 45 Nm of its 100 and each m/s² of base acceleration adds 19.5 Nm: 2.32 m/s²
at a share of 0.9, above the tip-over margin. With 1.8 kg in each hand and the torso bent further forward, arm
joint 1 (20 Nm) sets it at 0.79 m/s², below the tip-over margin of that pose (1.40 m/s²).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from r1_wbc.control.dynamics import RigidBodyDynamics
from r1_wbc.robot.config import PayloadConfig
from r1_wbc.robot.model import GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, RobotModel

UNIT_X = np.array([1.0, 0.0, 0.0])
UNIT_Y = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class TipOverMargin:
    """The tip-over margin of one pose: ``acceleration`` (m/s²) the centre of mass may have, ``g·d/(k·h)`` (0 when
    it is outside the triangle); ``distance`` ``d`` (m) of the centre of mass to the nearest side of the wheel
    triangle (negative outside); ``height`` ``h`` (m) above the floor; ``com`` (m, in ``base_link``)."""

    acceleration: float
    distance: float
    height: float
    com: np.ndarray

    @property
    def lever(self) -> float:
        """Horizontal distance of the centre of mass from the ``base_link`` origin (m)."""
        return float(np.hypot(self.com[0], self.com[1]))


@dataclass(frozen=True)
class TorqueMargin:
    """The horizontal base acceleration (m/s², any direction) within which gravity and the base's inertial load
    together ask no torso or arm joint for more than its share of its torque limit (:class:`TorqueLimits`), and the
    ``joint`` that sets it."""

    acceleration: float
    joint: str


class TorqueLimits:
    """The torque margin of the R1's poses (:meth:`margin`): ``min_i (share·τ_max,i − |τ_g,i|) / |(T_x,i, T_y,i)|``
    over the torso and arm joints (the module docstring derives it), with the payloads and torque limits of
    ``dynamics`` (read at each call: a payload change applies at once). A joint that the base's acceleration does not
    load (``|(T_x, T_y)|`` below 1e-9 Nm per m/s²) sets no bound."""

    def __init__(self, dynamics: RigidBodyDynamics, share: float) -> None:
        if not 0.0 < share <= 1.0:
            raise ValueError(f"torque share {share} must be in (0, 1]")
        self.dynamics = dynamics
        self.share = float(share)
        self.index = np.concatenate([dynamics.robot.v_index[group] for group in MOTOR_GROUPS])
        self.joints = [joint for group in MOTOR_GROUPS for joint in GROUP_JOINTS[group]]

    def margin(self, q: np.ndarray) -> TorqueMargin:
        """The margin at configuration ``q`` (Pinocchio layout)."""
        dynamics, index = self.dynamics, self.index
        gravity = dynamics.static_torques(q)[index]
        along_x = dynamics.static_torques(q, UNIT_X)[index] - gravity
        along_y = dynamics.static_torques(q, UNIT_Y)[index] - gravity
        limits = np.concatenate([dynamics.torque_limits[group] for group in MOTOR_GROUPS])
        load = np.hypot(along_x, along_y)
        room = np.maximum(self.share * limits - np.abs(gravity), 0.0)
        allowed = np.divide(room, load, out=np.full(load.shape, np.inf), where=load > 1e-9)
        i = int(np.argmin(allowed))
        return TorqueMargin(float(allowed[i]), self.joints[i] if np.isfinite(allowed[i]) else "")


def centripetal_acceleration(twist: np.ndarray, lever: float) -> float:
    """A bound (m/s²) on the centre of mass's acceleration while the base holds ``twist`` = (vx, vy, ω) (m/s, rad/s):
    ``|ω × (v + ω × r)| ≤ |ω|·(|v| + |ω|·|r|)`` with ``|r|`` = ``lever`` (m). Scaling the twist by ``s`` scales it by
    ``s²``."""
    omega = abs(float(twist[2]))
    return omega * (float(np.hypot(twist[0], twist[1])) + omega * lever)


class TipOver:
    """The tip-over margin of the R1's poses (:meth:`margin`), for wheels of ``wheel_radius`` (m), a safety factor
    (≥ 1) and the hand ``payloads`` (mass in kg, centre of mass in the gripper link frame in m)."""

    def __init__(self, robot: RobotModel, wheel_radius: float, safety_factor: float,
                 payloads: Mapping[str, PayloadConfig] | None = None) -> None:
        if not (wheel_radius > 0.0 and safety_factor >= 1.0):
            raise ValueError(f"wheel radius {wheel_radius} m must be > 0 and safety factor {safety_factor} >= 1")
        self.model = robot.model
        self.data = robot.model.createData()  # our own: the controller's data is not ours to overwrite
        self.safety_factor = float(safety_factor)
        self.gravity = float(np.linalg.norm(self.model.gravity.linear))
        self.mass = robot.total_mass
        self.payloads = [(robot.frame_ids[GRIPPER_FRAMES[arm]], payload.mass, np.asarray(payload.com, dtype=float))
                         for arm, payload in (payloads or {}).items() if payload.mass > 0.0]
        # The wheel centres lie on the steering axes (the steering joints turn them in place): the triangle is that
        # of the neutral configuration, the floor one wheel radius below the centres.
        pin.forwardKinematics(self.model, self.data, robot.neutral())
        centres = np.array([self.data.oMi[robot.joint_ids[name]].translation for name in GROUP_JOINTS["wheels"]])
        self.contacts = centres - np.array([0.0, 0.0, wheel_radius])
        self.floor = float(self.contacts[:, 2].mean())
        # Side i, from contact i to contact i + 1: inward unit normal n_i and offset b_i; the signed distance of a
        # point p to it is n_i·p − b_i (positive inside).
        self.normals = np.empty((3, 2))
        for i in range(3):
            a, b, c = self.contacts[i, :2], self.contacts[(i + 1) % 3, :2], self.contacts[(i + 2) % 3, :2]
            normal = np.array([a[1] - b[1], b[0] - a[0]]) / np.linalg.norm(b - a)
            self.normals[i] = normal if normal @ (c - a) > 0.0 else -normal
        self.offsets = np.einsum("ij,ij->i", self.normals, self.contacts[:, :2])

    def margin(self, q: np.ndarray) -> TipOverMargin:
        """The margin at configuration ``q`` (Pinocchio layout): centre of mass, wheel triangle, ``g·d/(k·h)``."""
        com = pin.centerOfMass(self.model, self.data, q)  # also places every joint (data.oMi)
        if self.payloads:
            weighted, mass = self.mass * com, self.mass
            for frame, payload_mass, point in self.payloads:
                weighted = weighted + payload_mass * pin.updateFramePlacement(self.model, self.data, frame).act(point)
                mass += payload_mass
            com = weighted / mass
        distance = float((self.normals @ com[:2] - self.offsets).min())
        height = float(com[2]) - self.floor
        allowed = self.gravity * distance / (self.safety_factor * height) if distance > 0.0 and height > 0.0 else 0.0
        return TipOverMargin(allowed, distance, height, np.array(com, dtype=float))
