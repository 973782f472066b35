"""Write ``urdf/r1.urdf`` from the R1's kinematic and inertial figures and our own collision primitives.

The figures (joint names, origins, axes, limits, masses, centres of mass, inertias) are the robot's and come
unchanged from ``urdf/model_figures.yaml``. The geometry is ours: cylinders and boxes sized to cover the real
links, used both as visual and collision geometry (no meshes), so that self-collision checks and the simulator
can use them.

Usage: ``python urdf/generate_urdf.py`` (rewrites ``urdf/r1.urdf`` and ``urdf/collisions.json``;
``tests/test_model.py`` checks that the committed files equal this script's output).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
FIGURES = HERE / "model_figures.yaml"
OUTPUT = HERE / "r1.urdf"
COLLISION_PAIRS = HERE / "collisions.json"  # placo reads this file beside the URDF
BODY_LINKS = ("base_link", "torso_link1", "torso_link2", "torso_link3", "torso_link4", "zed_link")

# Chassis footprint 675 x 636 mm (documented); the box spans from above the steering modules to the torso mount.
BASE_BOX_SIZE = (0.675, 0.636, 0.18)
BASE_BOX_CENTRE = (-0.033, 0.0, 0.211)
WHEEL_RADIUS = 0.07
WHEEL_WIDTH = 0.05

COLOURS = {
    "dark": (0.2, 0.2, 0.22, 1.0),
    "light": (0.85, 0.85, 0.88, 1.0),
    "accent": (0.95, 0.55, 0.1, 1.0),
}


def _fmt(values: tuple[float, ...] | list[float] | np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def _rpy_aligning_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (URDF fixed-axis x-y-z convention) of a frame whose z axis points along ``direction``."""
    d = direction / np.linalg.norm(direction)
    # Rotate z onto d: first about x (roll) then about y (pitch); R = Ry(pitch) @ Rx(roll) applied to z.
    roll = math.atan2(-d[1], math.hypot(d[0], d[2]))
    pitch = math.atan2(d[0], d[2])
    return (roll, pitch, 0.0)


def cylinder_between(p0: tuple[float, float, float], p1: tuple[float, float, float], radius: float,
                     pad: float = 0.0) -> dict:
    """A cylinder whose axis joins p0 and p1 (link frame, m), lengthened by ``pad`` at each end."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    axis = b - a
    length = float(np.linalg.norm(axis)) + 2.0 * pad
    return {"type": "cylinder", "radius": radius, "length": length,
            "xyz": tuple((a + b) / 2.0), "rpy": _rpy_aligning_z_to(axis)}


def box(size: tuple[float, float, float], centre: tuple[float, float, float]) -> dict:
    return {"type": "box", "size": size, "xyz": centre, "rpy": (0.0, 0.0, 0.0)}


def _child_offsets(figures: dict) -> dict[str, list[tuple[float, ...]]]:
    """Origins of every child joint, keyed by parent link: where each link hands over to the next (m)."""
    offsets: dict[str, list[tuple[float, ...]]] = {}
    for joint in figures["joints"]:
        offsets.setdefault(joint["parent"], []).append(tuple(joint["xyz"]))
    return offsets


def link_geometry(figures: dict) -> dict[str, list[tuple[dict, str]]]:
    """Our collision primitives per link, with a colour name each. Sizes in metres."""
    child = _child_offsets(figures)
    geometry: dict[str, list[tuple[dict, str]]] = {
        "base_link": [(box(BASE_BOX_SIZE, BASE_BOX_CENTRE), "dark")],
        "torso_link1": [(cylinder_between((0, 0, 0), child["torso_link1"][0], 0.085, pad=0.02), "light")],
        "torso_link2": [(cylinder_between((0, 0, 0), child["torso_link2"][0], 0.075, pad=0.02), "light")],
        "torso_link3": [(cylinder_between((0, 0, -0.02), (0, 0, 0.09), 0.075), "dark")],
        # Chest: from the waist yaw joint up to just above the shoulders (shoulder joints at z = 0.30285).
        "torso_link4": [(cylinder_between((0, 0, 0.0), (0, 0, 0.36), 0.10), "light")],
        "zed_link": [(box((0.04, 0.04, 0.18), (0.0, 0.0, 0.0)), "dark")],
    }
    for i in (1, 2, 3):
        geometry[f"steer_motor_link{i}"] = [(cylinder_between((0, 0, -0.06), (0, 0, 0.0), 0.05), "dark")]
        geometry[f"wheel_motor_link{i}"] = [
            (cylinder_between((0, -WHEEL_WIDTH / 2, 0), (0, WHEEL_WIDTH / 2, 0), WHEEL_RADIUS), "dark")]
    for side in ("left", "right"):
        arm_radii = {1: 0.045, 2: 0.045, 3: 0.04, 4: 0.038, 5: 0.035, 6: 0.035}
        geometry[f"{side}_arm_base_link"] = [
            (cylinder_between((0, 0, 0), child[f"{side}_arm_base_link"][0], 0.045), "dark")]
        for k in range(1, 6):
            link = f"{side}_arm_link{k}"
            geometry[link] = [(cylinder_between((0, 0, 0), child[link][0], arm_radii[k], pad=0.015),
                               "light" if k in (2, 4) else "dark")]
        # Link 6 carries the wrist flange; the gripper body hangs from the gripper link.
        geometry[f"{side}_arm_link6"] = [(cylinder_between((0, 0, 0), (0.03, 0, 0), 0.035), "dark")]
        # The gripper body and its fingers (which reach 0.047 m beyond the gripper link origin).
        geometry[f"{side}_gripper_link"] = [(cylinder_between((-0.075, 0, 0), (0.05, 0, 0), 0.045), "accent")]
        geometry[f"{side}_realsense_link"] = [(box((0.025, 0.09, 0.025), (0.0, 0.0, 0.0)), "dark")]
        for f in (1, 2):
            geometry[f"{side}_gripper_finger_link{f}"] = [(box((0.045, 0.012, 0.02), (-0.012, 0.0, 0.0)), "dark")]
    return geometry


def _geometry_element(parent: ET.Element, tag: str, shape: dict, colour: str | None) -> None:
    element = ET.SubElement(parent, tag)
    ET.SubElement(element, "origin", xyz=_fmt(shape["xyz"]), rpy=_fmt(shape["rpy"]))
    geom = ET.SubElement(element, "geometry")
    if shape["type"] == "box":
        ET.SubElement(geom, "box", size=_fmt(shape["size"]))
    else:
        ET.SubElement(geom, "cylinder", radius=f"{shape['radius']:.10g}", length=f"{shape['length']:.10g}")
    if colour is not None:
        ET.SubElement(element, "material", name=colour)


def build_urdf(figures: dict) -> ET.Element:
    robot = ET.Element("robot", name="r1")
    for name, rgba in COLOURS.items():
        material = ET.SubElement(robot, "material", name=name)
        ET.SubElement(material, "color", rgba=_fmt(rgba))
    geometry = link_geometry(figures)
    for link in figures["links"]:
        element = ET.SubElement(robot, "link", name=link["name"])
        inertial = ET.SubElement(element, "inertial")
        ET.SubElement(inertial, "origin", xyz=_fmt(link["com_xyz"]), rpy=_fmt(link["com_rpy"]))
        ET.SubElement(inertial, "mass", value=repr(float(link["mass"])))
        ET.SubElement(inertial, "inertia", **{k: repr(float(v)) for k, v in link["inertia"].items()})
        for shape, colour in geometry.get(link["name"], []):
            _geometry_element(element, "visual", shape, colour)
            _geometry_element(element, "collision", shape, None)
    for joint in figures["joints"]:
        element = ET.SubElement(robot, "joint", name=joint["name"], type=joint["type"])
        ET.SubElement(element, "origin", xyz=_fmt(joint["xyz"]), rpy=_fmt(joint["rpy"]))
        ET.SubElement(element, "parent", link=joint["parent"])
        ET.SubElement(element, "child", link=joint["child"])
        if "axis" in joint:
            ET.SubElement(element, "axis", xyz=_fmt(joint["axis"]))
        if "limit" in joint:
            ET.SubElement(element, "limit", **{k: repr(float(v)) for k, v in joint["limit"].items()})
    ET.indent(robot, space="  ")
    return robot


def render(figures_path: Path = FIGURES) -> str:
    """The URDF text for the figures at ``figures_path``."""
    figures = yaml.safe_load(figures_path.read_text())
    header = ("<?xml version=\"1.0\"?>\n"
              "<!-- Generated by urdf/generate_urdf.py from urdf/model_figures.yaml (figures of the vendor's "
              f"{figures['robot']}); geometry: our own primitives. Do not edit by hand. -->\n")
    return header + ET.tostring(build_urdf(figures), encoding="unicode") + "\n"


def collision_pairs() -> list[list[str]]:
    """Link pairs that self-collision avoidance checks: each forearm and hand against the body, each upper arm
    against the body below the shoulders, each wrist and hand against its own shoulder and upper arm (the elbow
    folds to −190°, the wrist bends ±95°), and the two arms against each other. Adjacent links, the shoulders
    (which touch the chest by design), link 4 against link 2 (12 mm apart across the elbow in the ready pose) and
    link 6 (inside the wrist and gripper primitives) are left out, and so are the fingers: closed, their boxes lie
    inside the gripper's cylinder, and the configurations the checks see carry no stroke (open 50 mm each, the boxes
    reach 25 mm beyond the cylinder: not covered). No listed pair is closer than 5 cm in the ready pose
    (tests/test_model.py checks)."""
    pairs = []
    for side in ("left", "right"):
        distal = [f"{side}_arm_link{k}" for k in (3, 4, 5)] + [f"{side}_gripper_link"]
        pairs += [[a, b] for a in distal for b in BODY_LINKS]
        pairs += [[f"{side}_arm_link2", b] for b in BODY_LINKS if b != "torso_link4"]
        pairs += [[a, f"{side}_arm_{b}"] for a in (f"{side}_arm_link5", f"{side}_gripper_link")
                  for b in ("base_link", "link1", "link2")]
    left = [f"left_arm_link{k}" for k in (2, 3, 4, 5)] + ["left_gripper_link"]
    right = [f"right_arm_link{k}" for k in (2, 3, 4, 5)] + ["right_gripper_link"]
    pairs += [[a, b] for a in left for b in right]
    return pairs


def render_collision_pairs() -> str:
    return "[\n" + ",\n".join(f"  {json.dumps(pair)}" for pair in collision_pairs()) + "\n]\n"


def main() -> int:
    OUTPUT.write_text(render())
    COLLISION_PAIRS.write_text(render_collision_pairs())
    return 0


if __name__ == "__main__":
    sys.exit(main())
