"""urdf/r1.urdf against the robot's figures, and RobotModel's groups, frames and mapping."""

from __future__ import annotations

import numpy as np
import psutil
import pinocchio as pin
import pytest
import yaml

from r1_wbc.robot.model import (DEFAULT_URDF, GRIPPER_FRAMES, GROUP_JOINTS, REPO_ROOT, ModelError, RobotModel,
                                matrix_quaternion)

FIGURES = yaml.safe_load((REPO_ROOT / "urdf" / "model_figures.yaml").read_text())
JOINTS = {j["name"]: j for j in FIGURES["joints"]}


@pytest.fixture(scope="module")
def model():
    return RobotModel()


def test_committed_urdf_is_the_generator_output():
    import importlib.util

    spec = importlib.util.spec_from_file_location("generate_urdf", REPO_ROOT / "urdf" / "generate_urdf.py")
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    assert DEFAULT_URDF.read_text() == generator.render(), "run: python urdf/generate_urdf.py"


def test_total_mass(model):
    assert model.total_mass == pytest.approx(102.1, abs=0.1)
    assert model.total_mass == pytest.approx(sum(link["mass"] for link in FIGURES["links"]), abs=1e-9)


def test_joint_names_axes_and_limits_match_the_figures(model):
    movable = {name: j for name, j in JOINTS.items() if j["type"] != "fixed"}
    assert set(model.model.names[1:]) == set(movable)
    for name, figure in movable.items():
        joint_id = model.model.getJointId(name)
        joint = model.model.joints[joint_id]
        shortname = joint.shortname()
        axis = np.asarray(figure["axis"])
        if figure["type"] == "prismatic":
            assert "P" in shortname
        # Pinocchio folds fixed joints into the placement: joint placement = parent link frame · URDF origin.
        parent = model.model.frames[model.model.getFrameId(figure["parent"])].placement
        origin = pin.SE3(_rpy_matrix(figure["rpy"]), np.asarray(figure["xyz"]))
        np.testing.assert_allclose(model.model.jointPlacements[joint_id].homogeneous,
                                   (parent * origin).homogeneous, atol=1e-12, err_msg=name)
        v = np.zeros(model.nv)
        v[joint.idx_v] = 1.0
        q = model.neutral()
        data = model.model.createData()
        pin.forwardKinematics(model.model, data, q, v)
        motion = data.v[joint_id]
        measured_axis = motion.linear if figure["type"] == "prismatic" else motion.angular
        np.testing.assert_allclose(measured_axis, axis, atol=1e-12, err_msg=name)
        if "limit" in figure:
            limit = figure["limit"]
            assert model.model.velocityLimit[joint.idx_v] == pytest.approx(limit["velocity"])
            assert model.model.effortLimit[joint.idx_v] == pytest.approx(limit["effort"])
            if figure["type"] != "continuous":
                assert model.model.lowerPositionLimit[joint.idx_q] == pytest.approx(limit["lower"])
                assert model.model.upperPositionLimit[joint.idx_q] == pytest.approx(limit["upper"])


def test_link_inertias_match_the_figures(model):
    from xml.etree import ElementTree as ET

    links = {link.get("name"): link for link in ET.parse(DEFAULT_URDF).getroot().iter("link")}
    for figure in FIGURES["links"]:
        inertial = links[figure["name"]].find("inertial")
        assert float(inertial.find("mass").get("value")) == figure["mass"]
        origin = inertial.find("origin")
        assert [float(x) for x in origin.get("xyz").split()] == figure["com_xyz"]
        assert [float(x) for x in origin.get("rpy").split()] == figure["com_rpy"]
        inertia = inertial.find("inertia")
        assert {k: float(inertia.get(k)) for k in figure["inertia"]} == figure["inertia"]
    # Pinocchio lumps links joined by fixed joints into one body per joint: masses add up per body.
    mass_per_joint = np.zeros(model.model.njoints)
    for figure in FIGURES["links"]:
        mass_per_joint[model.model.frames[model.model.getFrameId(figure["name"])].parentJoint] += figure["mass"]
    np.testing.assert_allclose([inertia.mass for inertia in model.model.inertias], mass_per_joint, atol=1e-9)


def _rpy_matrix(rpy):
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _chain_transform(link):
    """base_link → link at the zero pose, composed from the figures' joint origins (independent of Pinocchio)."""
    by_child = {j["child"]: j for j in FIGURES["joints"]}
    transform = np.eye(4)
    while link != "base_link":
        joint = by_child[link]
        step = np.eye(4)
        step[:3, :3] = _rpy_matrix(joint["rpy"])
        step[:3, 3] = joint["xyz"]
        transform = step @ transform
        link = joint["parent"]
    return transform


@pytest.mark.parametrize("frame", sorted(GRIPPER_FRAMES.values()))
def test_gripper_forward_kinematics_at_zero_pose(model, frame):
    expected = _chain_transform(frame)
    pose = model.frame_pose(model.neutral(), frame)
    np.testing.assert_allclose(pose.translation, expected[:3, 3], atol=1e-9)
    np.testing.assert_allclose(pose.rotation, expected[:3, :3], atol=1e-9)


def test_groups_map_driver_order_to_model_order(model):
    rng = np.random.default_rng(0)
    values = {group: rng.uniform(-1.0, 1.0, len(joints)) for group, joints in GROUP_JOINTS.items()}
    q = model.configuration(values)
    for group, joints in GROUP_JOINTS.items():
        np.testing.assert_allclose(model.get_group(q, group), values[group], atol=1e-12)
        for i, name in enumerate(joints):
            joint = model.model.joints[model.model.getJointId(name)]
            if group == "wheels":
                assert np.arctan2(q[joint.idx_q + 1], q[joint.idx_q]) == pytest.approx(values[group][i])
            else:
                assert q[joint.idx_q] == pytest.approx(values[group][i])


def test_group_sizes_and_frames(model):
    sizes = {group: model.group_size(group) for group in GROUP_JOINTS}
    assert sizes == {"steering": 3, "wheels": 3, "torso": 4, "left_arm": 6, "right_arm": 6,
                     "left_gripper": 2, "right_gripper": 2}
    assert set(model.frame_ids) == {"base_link", "torso_link4", "left_gripper_link", "right_gripper_link"}


def test_set_group_rejects_the_wrong_size(model):
    with pytest.raises(ValueError, match="left_arm: expected 6 positions"):
        model.set_group(model.neutral(), "left_arm", np.zeros(5))


def test_unknown_frame_is_named(model):
    with pytest.raises(ModelError, match="unknown frame 'hand'"):
        model.frame_pose(model.neutral(), "hand")


def test_another_urdf_loads_by_path(tmp_path):
    urdf = tmp_path / "vendor.urdf"
    urdf.write_text(DEFAULT_URDF.read_text())
    assert RobotModel(urdf).nv == 26


def test_a_urdf_without_the_r1_joints_is_refused(tmp_path):
    urdf = tmp_path / "other.urdf"
    urdf.write_text('<robot name="x"><link name="base_link"/></robot>')
    with pytest.raises(ModelError, match="joints missing from the model: steer_motor_joint1"):
        RobotModel(urdf)


def test_a_missing_urdf_is_named(tmp_path):
    with pytest.raises(ModelError, match="URDF not found"):
        RobotModel(tmp_path / "nope.urdf")


def test_matrix_quaternion_is_pinocchios_rotation_with_w_positive_and_keeps_no_memory():
    rng = np.random.default_rng(3)
    for _ in range(200):
        rotation = pin.SE3.Random().rotation if rng.random() < 0.9 else np.diag([1.0, -1.0, -1.0])  # (w = 0)
        x, y, z, w = matrix_quaternion(rotation)
        assert w >= 0.0 and abs(x * x + y * y + z * z + w * w - 1.0) < 1e-12
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), rotation, atol=1e-12)
    # pin.Quaternion(matrix) leaks 80 bytes a call (15 MiB here); the helper must not
    process = psutil.Process()
    rotation = pin.SE3.Random().rotation
    for _ in range(20_000):
        matrix_quaternion(rotation)
    before = process.memory_info().rss
    for _ in range(200_000):
        matrix_quaternion(rotation)
    assert process.memory_info().rss - before < 3 * 2**20
