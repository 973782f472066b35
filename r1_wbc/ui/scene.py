"""The robot drawn in a viser scene from the URDF's visual primitives, posed by forward kinematics.

The scene tree is ``/robot`` (the base, placed at its odometry pose in the world, which is ``odom``), with one
child frame per URDF link that has visuals (``/robot/<link>``, posed in ``base_link``) holding that link's
boxes, cylinders and spheres. Positions are in metres, orientations are quaternions ``(w, x, y, z)``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pinocchio as pin
import viser

from r1_wbc.robot.model import BASE_FRAME, ModelError, RobotModel, matrix_quaternion

ROBOT_NODE = "/robot"

# Where the page's camera starts (world = odom, metres): front-left of the robot, above its hands.
CAMERA_POSITION = (2.2, 1.3, 1.6)
CAMERA_LOOK_AT = (0.1, 0.0, 0.7)
CAMERA_FOV_RAD = 60.0 * math.pi / 180.0  # vertical field of view

DEFAULT_RGB = (180, 180, 185)
POSE_DECIMALS = 4  # drawn poses are rounded to 0.1 mm and 1e-4 in each quaternion component


@dataclass(frozen=True)
class Visual:
    """One visual primitive of a link.

    ``shape`` is ``box`` (``size`` = x, y, z edge lengths in m), ``cylinder`` (``size`` = radius, length in m,
    the length along the local z axis) or ``sphere`` (``size`` = radius in m). ``position`` (m) and ``wxyz``
    place it in its link's frame; ``rgb`` is 0–255.
    """

    link: str
    shape: Literal["box", "cylinder", "sphere"]
    size: tuple[float, ...]
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    rgb: tuple[int, int, int]


@dataclass(frozen=True)
class UrdfVisuals:
    """The drawable visuals of a URDF and the ones that cannot be drawn (``skipped``: "link: geometry")."""

    visuals: tuple[Visual, ...]
    skipped: tuple[str, ...]


def _floats(text: str | None, count: int, what: str, default: tuple[float, ...]) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise ModelError(f"{what}: {text!r} is not a list of numbers") from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ModelError(f"{what}: needs {count} finite numbers, got {text!r}")
    return values


def _rgb(rgba: tuple[float, ...]) -> tuple[int, int, int]:
    return tuple(int(round(255 * min(max(c, 0.0), 1.0))) for c in rgba[:3])  # type: ignore[return-value]


def rpy_to_wxyz(rpy: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """URDF roll, pitch, yaw (rad, fixed axes x-y-z) → unit quaternion (w, x, y, z)."""
    x, y, z, w = matrix_quaternion(pin.rpy.rpyToMatrix(*rpy))
    return w, x, y, z


def read_visuals(urdf_path: Path | str) -> UrdfVisuals:
    """Every ``<visual>`` primitive of ``urdf_path`` with its link, origin and material colour.

    Mesh visuals are listed in ``skipped`` (this viewer draws primitives only). A malformed origin, size or
    colour raises :class:`ModelError` naming the link.
    """
    path = Path(urdf_path)
    try:
        root = ElementTree.parse(path).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise ModelError(f"{path}: cannot read the URDF: {exc}") from None
    materials: dict[str, tuple[int, int, int]] = {}
    for material in root.findall("material"):
        color = material.find("color")
        if color is not None:
            materials[material.get("name", "")] = _rgb(_floats(color.get("rgba"), 4, f"{path}: material "
                                                               f"{material.get('name')!r} rgba", (0, 0, 0, 1)))
    visuals: list[Visual] = []
    skipped: list[str] = []
    for link in root.findall("link"):
        name = link.get("name", "")
        for visual in link.findall("visual"):
            what = f"{path}: link {name!r} visual"
            origin = visual.find("origin")
            xyz = _floats(origin.get("xyz") if origin is not None else None, 3, f"{what} origin xyz", (0, 0, 0))
            rpy = _floats(origin.get("rpy") if origin is not None else None, 3, f"{what} origin rpy", (0, 0, 0))
            rgb = DEFAULT_RGB
            material = visual.find("material")
            if material is not None:
                color = material.find("color")
                if color is not None:
                    rgb = _rgb(_floats(color.get("rgba"), 4, f"{what} material rgba", (0, 0, 0, 1)))
                else:
                    rgb = materials.get(material.get("name", ""), DEFAULT_RGB)
            geometry = visual.find("geometry")
            shape = geometry[0] if geometry is not None and len(geometry) else None
            if shape is None:
                raise ModelError(f"{what}: has no geometry")
            if shape.tag == "box":
                size = _floats(shape.get("size"), 3, f"{what} box size", (0, 0, 0))
            elif shape.tag == "cylinder":
                size = (_floats(shape.get("radius"), 1, f"{what} cylinder radius", (0,))[0],
                        _floats(shape.get("length"), 1, f"{what} cylinder length", (0,))[0])
            elif shape.tag == "sphere":
                size = _floats(shape.get("radius"), 1, f"{what} sphere radius", (0,))
            else:
                skipped.append(f"{name}: {shape.tag}")
                continue
            if min(size) <= 0.0:
                raise ModelError(f"{what}: {shape.tag} dimensions must be positive, got {size}")
            visuals.append(Visual(name, shape.tag, size, xyz, rpy_to_wxyz(rpy), rgb))  # type: ignore[arg-type]
    return UrdfVisuals(tuple(visuals), tuple(skipped))


def se3_to_wxyz_position(pose: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    """A Pinocchio pose → (quaternion w, x, y, z; translation in m), as viser takes them, rounded to
    :data:`POSE_DECIMALS` so that a robot at rest sends the page nothing (the page redraws only on change)."""
    x, y, z, w = matrix_quaternion(pose.rotation)
    return np.round([w, x, y, z], POSE_DECIMALS), np.round(pose.translation, POSE_DECIMALS)


def yaw_to_wxyz(yaw: float) -> np.ndarray:
    """A rotation of ``yaw`` rad about z as a quaternion (w, x, y, z)."""
    return np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])


class RobotScene:
    """The robot's primitives in ``server``'s scene under :data:`ROBOT_NODE`, posed by :meth:`update`."""

    def __init__(self, server: viser.ViserServer, robot: RobotModel, visuals: UrdfVisuals) -> None:
        self.robot = robot
        self.base = server.scene.add_frame(ROBOT_NODE, show_axes=False)
        self.links = sorted({v.link for v in visuals.visuals})
        unknown = [link for link in self.links if not robot.model.existFrame(link)]
        if unknown:
            raise ModelError(f"{robot.urdf_path}: links with visuals missing from the model: {', '.join(unknown)}")
        self.link_frames = {link: server.scene.add_frame(f"{ROBOT_NODE}/{link}", show_axes=False)
                            for link in self.links}
        for i, visual in enumerate(visuals.visuals):
            name = f"{ROBOT_NODE}/{visual.link}/visual_{i}"
            if visual.shape == "box":
                server.scene.add_box(name, color=visual.rgb, dimensions=visual.size, position=visual.position,
                                     wxyz=visual.wxyz)
            elif visual.shape == "cylinder":
                server.scene.add_cylinder(name, radius=visual.size[0], height=visual.size[1], color=visual.rgb,
                                          position=visual.position, wxyz=visual.wxyz)
            else:
                server.scene.add_icosphere(name, radius=visual.size[0], color=visual.rgb, position=visual.position)

    def update(self, q: np.ndarray, base_xy: tuple[float, float], base_yaw: float) -> None:
        """Pose every link from the configuration ``q`` (Pinocchio layout) and the base from odometry
        (``base_xy`` in m and ``base_yaw`` in rad, in the world frame ``odom``)."""
        poses = self.robot.frame_poses(q, self.links, BASE_FRAME)
        self.base.position = np.round((base_xy[0], base_xy[1], 0.0), POSE_DECIMALS)
        self.base.wxyz = np.round(yaw_to_wxyz(base_yaw), POSE_DECIMALS)
        for link, frame in self.link_frames.items():
            frame.wxyz, frame.position = se3_to_wxyz_position(poses[link])
