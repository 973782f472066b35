"""The R1's kinematics and static gravity as CasADi expressions, generated from the Pinocchio model of our URDF.

PyPI's Pinocchio has no ``pinocchio.casadi``, so the expressions are written here from the model's own data: each
joint's placement in its parent ``(R_o, p_o)``, its type and axis, and each body's mass ``m`` and centre of mass
``c`` (in the joint frame). With ``Rot(a, θ)`` Rodrigues' rotation about the unit axis ``a``:

- revolute (``RX``, ``RY``, ``RZ``, ``RevoluteUnaligned``): ``R = R_parent·R_o·Rot(a, θ)``,
  ``p = p_parent + R_parent·p_o``;
- prismatic (``PX``, ``PY``, ``PZ``, ``PrismaticUnaligned``): ``p = p_parent + R_parent·(p_o + R_o·a·d)``;
- unbounded revolute (``RUB*``, the wheels; ``q = (cos θ, sin θ)``): as revolute, from the cosine and sine.

The generalized gravity of a fixed-base tree (what the motors must hold, Pinocchio's
``computeGeneralizedGravity``) is, with ``g = (0, 0, −9.81)`` m/s², ``M_j`` the mass and ``S_j = Σ m_i·c_i`` the
first moment of everything below joint ``j`` (in ``base_link``), ``a_j`` its axis and ``p_j`` its origin there:

- revolute: ``τ_j = −a_j · ((S_j − M_j·p_j) × g)`` (N·m);
- prismatic: ``τ_j = −M_j · (a_j · g)`` (N).

A payload (a point mass at a frame) is a body of the frame's joint. :mod:`tests.test_planning` checks frames and
gravity against Pinocchio at random configurations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from r1_wbc.robot.model import RobotModel

AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class PointMass:
    """A payload: ``mass`` (kg) at ``com`` (m) in ``frame``."""

    frame: str
    mass: float
    com: tuple[float, float, float]


def _rotation(axis: np.ndarray, cosine: ca.SX, sine: ca.SX) -> ca.SX:
    """Rodrigues: ``Rot(a, θ) = I + sin θ·[a]× + (1 − cos θ)·[a]×²`` for a unit ``axis``, from ``cos θ``, ``sin θ``."""
    x, y, z = (float(c) for c in axis)
    skew = ca.SX(np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]))
    return ca.SX.eye(3) + sine * skew + (1.0 - cosine) * (skew @ skew)


def _joint_axis(joint: pin.JointModel) -> tuple[str, np.ndarray]:
    """``("revolute" | "unbounded" | "prismatic", unit axis in the joint frame)`` of a supported joint."""
    name = joint.shortname().removeprefix("JointModel")
    if name in ("RevoluteUnaligned", "PrismaticUnaligned"):
        axis = np.asarray(joint.extract().axis, float)
        return ("revolute" if name.startswith("Revolute") else "prismatic"), axis / np.linalg.norm(axis)
    kinds = {"R": "revolute", "RUB": "unbounded", "P": "prismatic"}
    if name[:-1] in kinds and name[-1] in AXES:
        return kinds[name[:-1]], np.array(AXES[name[-1]])
    raise ValueError(f"joint type {name} is not supported by the symbolic model")


class SymbolicModel:
    """Forward kinematics and static gravity of ``robot`` as CasADi expressions of the configuration ``q``
    (Pinocchio's ``nq`` layout), with optional payloads; see the module docstring for the equations."""

    def __init__(self, robot: RobotModel, payloads: Sequence[PointMass] = ()) -> None:
        self.robot = robot
        model = robot.model
        self._joints = [_joint_axis(model.joints[i]) for i in range(1, model.njoints)]
        self._bodies: list[list[tuple[float, np.ndarray]]] = [
            [(float(model.inertias[i].mass), np.asarray(model.inertias[i].lever, float))] for i in range(model.njoints)]
        for payload in payloads:
            if payload.mass > 0.0:
                frame = model.frames[self._frame_id(payload.frame)]
                self._bodies[frame.parentJoint].append((payload.mass, frame.placement.act(np.asarray(payload.com,
                                                                                                     float))))

    def _frame_id(self, frame: str) -> int:
        if not self.robot.model.existFrame(frame):
            raise ValueError(f"no frame {frame!r} in {self.robot.urdf_path}")
        return self.robot.model.getFrameId(frame)

    def joint_placements(self, q: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
        """``(R, p)`` of every joint frame in ``base_link`` (index 0: the root, identity)."""
        model = self.robot.model
        placements: list[tuple[ca.SX, ca.SX]] = [(ca.SX.eye(3), ca.SX.zeros(3))]
        for i in range(1, model.njoints):
            kind, axis = self._joints[i - 1]
            origin = model.jointPlacements[i]
            parent_rotation, parent_position = placements[model.parents[i]]
            rotation_o = parent_rotation @ ca.SX(origin.rotation)
            position = parent_position + parent_rotation @ ca.SX(origin.translation)
            index = model.joints[i].idx_q
            if kind == "revolute":
                rotation = rotation_o @ _rotation(axis, ca.cos(q[index]), ca.sin(q[index]))
            elif kind == "unbounded":
                rotation = rotation_o @ _rotation(axis, q[index], q[index + 1])
            else:
                rotation = rotation_o
                position = position + rotation_o @ ca.SX(axis) * q[index]
            placements.append((rotation, position))
        return placements

    def frame_pose(self, q: ca.SX, frame: str, placements: list[tuple[ca.SX, ca.SX]] | None = None
                   ) -> tuple[ca.SX, ca.SX]:
        """``(R, p)`` of ``frame`` in ``base_link`` (pass ``placements`` to reuse those of ``q``)."""
        placements = self.joint_placements(q) if placements is None else placements
        model_frame = self.robot.model.frames[self._frame_id(frame)]
        rotation, position = placements[model_frame.parentJoint]
        return (rotation @ ca.SX(model_frame.placement.rotation),
                position + rotation @ ca.SX(model_frame.placement.translation))

    def gravity(self, q: ca.SX, placements: list[tuple[ca.SX, ca.SX]] | None = None,
                gravity: Sequence[float] = (0.0, 0.0, -9.81)) -> ca.SX:
        """The generalized gravity (``nv``; N·m or N) at ``q``: the torques that hold the robot still."""
        model = self.robot.model
        placements = self.joint_placements(q) if placements is None else placements
        g = ca.SX(np.asarray(gravity, float))
        # Mass and first moment (in base_link) of each joint's own bodies, then summed up the tree (children first).
        mass = [sum(m for m, _ in bodies) for bodies in self._bodies]
        moment = [sum((m * (placements[i][1] + placements[i][0] @ ca.SX(c)) for m, c in self._bodies[i]),
                      ca.SX.zeros(3)) for i in range(model.njoints)]
        for i in range(model.njoints - 1, 0, -1):
            mass[model.parents[i]] += mass[i]
            moment[model.parents[i]] = moment[model.parents[i]] + moment[i]
        torques = ca.SX.zeros(model.nv)
        for i in range(1, model.njoints):
            kind, axis = self._joints[i - 1]
            rotation, position = placements[i]
            world_axis = rotation @ ca.SX(axis)
            index = model.joints[i].idx_v
            if kind == "prismatic":
                torques[index] = -mass[i] * ca.dot(world_axis, g)
            else:
                torques[index] = -ca.dot(world_axis, ca.cross(moment[i] - mass[i] * position, g))
        return torques
