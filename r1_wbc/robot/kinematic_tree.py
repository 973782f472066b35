"""The URDF's kinematic tree as robot_state_publisher publishes it: every joint's parent and child link, and the
child link's pose in its parent at given joint positions (computed from the URDF alone, not through Pinocchio).

A joint with origin ``(p_o, R_o)`` (the URDF's ``xyz`` in m and ``rpy`` in rad, fixed axes: ``R_o = Rz(y)·Ry(p)·Rx(r)``)
and unit axis ``a`` (in the joint frame) places its child link in its parent link at

- revolute, continuous, position ``θ`` (rad): ``p = p_o``, ``R = R_o · Rot(a, θ)``;
- prismatic, position ``d`` (m): ``p = p_o + R_o·a·d``, ``R = R_o``;
- fixed: ``p = p_o``, ``R = R_o`` (constant: what ``/tf_static`` carries).

Rotations are unit quaternions ``(x, y, z, w)``, the order of geometry_msgs: ``Rot(a, θ) = (a·sin(θ/2), cos(θ/2))`` and
``R_o · Rot(a, θ)`` is the Hamilton product ``q_o ⊗ q_a``. Floating, planar and mimic joints are refused.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from r1_wbc.robot.model import ModelError

MOVING = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class TreeJoint:
    """One URDF joint: its type, parent and child links, origin (m; quaternion x, y, z, w) and unit axis."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    axis: tuple[float, float, float]


@dataclass(frozen=True)
class LinkTransforms:
    """Poses of child links in their parent links: ``translations`` (n × 3, m) and ``rotations`` (n × 4, unit
    quaternions x, y, z, w), one row per (``parents[i]``, ``children[i]``)."""

    parents: tuple[str, ...]
    children: tuple[str, ...]
    translations: np.ndarray
    rotations: np.ndarray


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """URDF roll, pitch, yaw (rad, fixed axes: ``Rz(yaw)·Ry(pitch)·Rx(roll)``) → quaternion (x, y, z, w)."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of n × 3 arrays (``np.cross`` costs several times more on small arrays)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def quaternion_product(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product ``q ⊗ r`` of n × 4 arrays of quaternions (x, y, z, w):
    ``(q_w·r_v + r_w·q_v + q_v × r_v, q_w·r_w − q_v·r_v)``."""
    qv, qw, rv, rw = q[:, :3], q[:, 3:], r[:, :3], r[:, 3:]
    product = np.empty((len(q), 4))
    product[:, :3] = qw * rv + rw * qv + cross(qv, rv)
    product[:, 3] = qw[:, 0] * rw[:, 0] - (qv * rv).sum(axis=1)
    return product


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise rotation of vectors ``v`` (n × 3) by unit quaternions ``q`` (n × 4, x, y, z, w):
    ``v + 2w(u × v) + 2u × (u × v)`` with ``u`` the vector part."""
    u, w = q[:, :3], q[:, 3:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def _floats(element: ElementTree.Element | None, key: str, default: tuple[float, ...], what: str) -> tuple[float, ...]:
    text = element.get(key) if element is not None else None
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise ModelError(f"{what}: {key}={text!r} is not a list of numbers") from None
    if len(values) != len(default) or not all(math.isfinite(v) for v in values):
        raise ModelError(f"{what}: {key}={text!r} needs {len(default)} finite numbers")
    return values


class KinematicTree:
    """The joints of a URDF between its links; ``moving`` (revolute, continuous, prismatic) in file order, whose
    positions :meth:`moving_transforms` takes in that order, and ``fixed``."""

    def __init__(self, joints: list[TreeJoint], source: str) -> None:
        children = [joint.child for joint in joints]
        twice = sorted({child for child in children if children.count(child) > 1})
        if twice:
            raise ModelError(f"{source}: links with more than one parent joint: {', '.join(twice)}")
        roots = sorted({joint.parent for joint in joints} - set(children))
        if len(roots) != 1:
            raise ModelError(f"{source}: the joints must form one tree, found roots {roots}")
        self.root = roots[0]
        self.links: tuple[str, ...] = (self.root, *children)
        self.moving = tuple(joint for joint in joints if joint.kind in MOVING)
        self.fixed = tuple(joint for joint in joints if joint.kind == "fixed")
        self.moving_names = tuple(joint.name for joint in self.moving)
        self._origin_xyz = np.array([joint.xyz for joint in self.moving], dtype=float).reshape(-1, 3)
        self._origin_rotation = np.array([joint.quaternion for joint in self.moving], dtype=float).reshape(-1, 4)
        axes = np.array([joint.axis for joint in self.moving], dtype=float).reshape(-1, 3)
        self._revolute = np.array([joint.kind != "prismatic" for joint in self.moving], dtype=bool)
        self._axes = axes
        # R_o·a for prismatic joints (0 for the others): the direction a position moves the child (parent frame).
        self._slide = np.where(self._revolute[:, None], 0.0, rotate(self._origin_rotation, axes))

    @classmethod
    def from_urdf(cls, path: Path | str) -> KinematicTree:
        """The tree of the URDF file at ``path``; :class:`ModelError` names the file and the joint at fault."""
        path = Path(path)
        try:
            root = ElementTree.parse(path).getroot()
        except (OSError, ElementTree.ParseError) as exc:
            raise ModelError(f"{path}: cannot read the URDF: {exc}") from None
        joints = []
        for element in root.findall("joint"):
            name, kind = element.get("name", ""), element.get("type", "")
            what = f"{path}: joint {name!r}"
            if kind not in (*MOVING, "fixed"):
                raise ModelError(f"{what}: type {kind!r} is not supported (revolute, continuous, prismatic, fixed)")
            if element.find("mimic") is not None:
                raise ModelError(f"{what}: mimic joints are not supported")
            parent, child = element.find("parent"), element.find("child")
            if parent is None or child is None or not parent.get("link") or not child.get("link"):
                raise ModelError(f"{what}: needs a parent and a child link")
            origin = element.find("origin")
            xyz = _floats(origin, "xyz", (0.0, 0.0, 0.0), what)
            rpy = _floats(origin, "rpy", (0.0, 0.0, 0.0), what)
            axis = np.array(_floats(element.find("axis"), "xyz", (1.0, 0.0, 0.0), what))
            norm = float(np.linalg.norm(axis))
            if kind != "fixed" and norm < 1e-9:
                raise ModelError(f"{what}: axis is zero")
            joints.append(TreeJoint(name, kind, parent.get("link"), child.get("link"), xyz, rpy_quaternion(*rpy),
                                    tuple(float(c) for c in axis / (norm if norm > 0.0 else 1.0))))
        return cls(joints, str(path))

    def fixed_transforms(self) -> LinkTransforms:
        """The child of every fixed joint in its parent (constant)."""
        return LinkTransforms(tuple(j.parent for j in self.fixed), tuple(j.child for j in self.fixed),
                              np.array([j.xyz for j in self.fixed], dtype=float).reshape(-1, 3),
                              np.array([j.quaternion for j in self.fixed], dtype=float).reshape(-1, 4))

    def moving_transforms(self, positions: np.ndarray) -> LinkTransforms:
        """The child of every moving joint in its parent at ``positions`` (rad or m, in :attr:`moving_names`
        order)."""
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (len(self.moving),):
            raise ValueError(f"expected {len(self.moving)} joint positions, got shape {positions.shape}")
        half = np.where(self._revolute, 0.5 * positions, 0.0)
        turn = np.empty((len(half), 4))
        turn[:, :3] = self._axes * np.sin(half)[:, None]
        turn[:, 3] = np.cos(half)
        return LinkTransforms(tuple(j.parent for j in self.moving), tuple(j.child for j in self.moving),
                              self._origin_xyz + self._slide * positions[:, None],
                              quaternion_product(self._origin_rotation, turn))
