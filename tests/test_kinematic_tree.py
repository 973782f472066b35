"""The URDF's kinematic tree (r1_wbc.robot.kinematic_tree) against Pinocchio's forward kinematics of the same file."""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree

import numpy as np
import pinocchio as pin
import pytest

from r1_wbc.robot.kinematic_tree import KinematicTree, rpy_quaternion
from r1_wbc.robot.model import DEFAULT_URDF, GROUP_JOINTS, ModelError


def _matrix(translation: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    x, y, z, w = quaternion
    pose = np.eye(4)
    pose[:3, :3] = pin.Quaternion(w, x, y, z).toRotationMatrix()
    pose[:3, 3] = translation
    return pose


def _poses_in_root(tree: KinematicTree, positions: np.ndarray) -> dict[str, np.ndarray]:
    """Every link's pose in the root, composing the tree's parent → child transforms."""
    edges = {}
    for transforms in (tree.fixed_transforms(), tree.moving_transforms(positions)):
        for i, child in enumerate(transforms.children):
            edges[child] = (transforms.parents[i], _matrix(transforms.translations[i], transforms.rotations[i]))
    poses = {tree.root: np.eye(4)}

    def pose(link: str) -> np.ndarray:
        if link not in poses:
            parent, local = edges[link]
            poses[link] = pose(parent) @ local
        return poses[link]

    return {link: pose(link) for link in tree.links}


def _turned_urdf(tmp_path) -> str:
    """The R1's URDF with a random rotation in every joint origin and a random unit axis for every moving joint (the
    R1's own origins are unrotated, so the order of the rotations would go unchecked)."""
    rng = np.random.default_rng(3)
    root = ElementTree.parse(DEFAULT_URDF).getroot()
    for joint in root.findall("joint"):
        origin = joint.find("origin")
        origin.set("rpy", " ".join(f"{v:.6f}" for v in rng.uniform(-3.0, 3.0, 3)))
        axis = joint.find("axis")
        if axis is not None:
            axis.set("xyz", " ".join(f"{v:.6f}" for v in rng.normal(size=3)))
    path = tmp_path / "turned.urdf"
    ElementTree.ElementTree(root).write(path)
    return str(path)


@pytest.mark.parametrize("turned", [False, True], ids=["r1", "turned origins"])
def test_every_link_pose_equals_pinocchio_forward_kinematics(turned, tmp_path):
    urdf = _turned_urdf(tmp_path) if turned else str(DEFAULT_URDF)
    tree = KinematicTree.from_urdf(urdf)
    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    assert tree.root == "base_link"
    assert set(tree.links) == {frame.name for frame in model.frames if frame.type == pin.FrameType.BODY}
    assert set(tree.moving_names) == {name for joints in GROUP_JOINTS.values() for name in joints}
    rng = np.random.default_rng(7)
    for _ in range(20):
        positions = rng.uniform(-2.0, 2.0, len(tree.moving_names))
        q = pin.neutral(model)
        for name, value in zip(tree.moving_names, positions):
            joint = model.joints[model.getJointId(name)]
            if joint.nq == 2:  # continuous: cos, sin
                q[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
            else:
                q[joint.idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        poses = _poses_in_root(tree, positions)
        for link, pose in poses.items():
            expected = data.oMf[model.getFrameId(link, pin.FrameType.BODY)].homogeneous
            np.testing.assert_allclose(pose, expected, atol=1e-12, err_msg=link)


def test_rpy_follows_the_urdf_convention():
    roll, pitch, yaw = 0.3, -0.7, 1.9
    x, y, z, w = rpy_quaternion(roll, pitch, yaw)
    np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), pin.rpy.rpyToMatrix(roll, pitch, yaw),
                               atol=1e-14)


def test_bad_urdfs_are_refused_naming_the_joint(tmp_path):
    text = DEFAULT_URDF.read_text()
    cases = {
        "floating": text.replace('name="torso_joint1" type="revolute"', 'name="torso_joint1" type="floating"'),
        "mimic": text.replace('<joint name="torso_joint2" type="revolute">',
                              '<joint name="torso_joint2" type="revolute"><mimic joint="torso_joint1"/>'),
        "origin": text.replace('<joint name="torso_joint3" type="revolute">',
                               '<joint name="torso_joint3" type="revolute"><origin xyz="0 nan 0"/>', 1),
    }
    messages = {"floating": "joint 'torso_joint1': type 'floating' is not supported",
                "mimic": "joint 'torso_joint2': mimic joints are not supported",
                "origin": "joint 'torso_joint3'"}
    for name, broken in cases.items():
        assert broken != text, name
        path = tmp_path / f"{name}.urdf"
        path.write_text(broken)
        with pytest.raises(ModelError, match=messages[name]):
            KinematicTree.from_urdf(path)
    with pytest.raises(ValueError, match="joint positions"):
        KinematicTree.from_urdf(DEFAULT_URDF).moving_transforms(np.zeros(3))
