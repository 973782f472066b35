"""Validation of user commands: what is refused, with which message, and what a good command becomes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from r1_wbc.control.commands import CommandError, check_age, in_base, joint_target, pose_target
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import RobotModel

CONFIG = load_config()


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture(scope="module")
def q(robot):
    return robot.configuration(CONFIG.ready_pose)


def test_an_empty_frame_means_torso_link4_where_the_target_is_tracked(robot, q):
    target = pose_target(robot, q, "left_arm", "", np.array([0.3, 0.2, 0.1]), np.array([0.0, 0.0, 0.0, 1.0]))
    assert target.frame == "torso_link4"
    expected = np.eye(4)
    expected[:3, 3] = [0.3, 0.2, 0.1]
    np.testing.assert_allclose(target.pose, expected, atol=1e-12)
    torso = robot.frame_pose(q, "torso_link4").homogeneous
    np.testing.assert_allclose(in_base(robot, q, target), torso @ expected, atol=1e-12)


def test_a_target_in_another_frame_is_fixed_in_base_link_at_its_arrival(robot, q):
    target = pose_target(robot, q, "left_arm", "left_gripper_link", np.array([0.0, 0.0, 0.05]),
                         np.array([0.0, 0.0, 0.0, 1.0]))
    hand = robot.frame_pose(q, "left_gripper_link").homogeneous
    assert target.frame == "base_link"
    np.testing.assert_allclose(target.pose[:3, 3], hand[:3, :3] @ [0.0, 0.0, 0.05] + hand[:3, 3], atol=1e-12)
    assert not target.position_only


def test_an_all_zero_quaternion_means_position_only(robot, q):
    target = pose_target(robot, q, "right_arm", "base_link", np.array([0.4, -0.2, 0.9]), np.zeros(4))
    assert target.position_only
    np.testing.assert_allclose(target.pose[:3, 3], [0.4, -0.2, 0.9])


@pytest.mark.parametrize("frame, position, quaternion, message", [
    ("base_link", [0.1, math.nan, 0.0], [0, 0, 0, 1], "non-finite value"),
    ("base_link", [0.1, 0.0, math.inf], [0, 0, 0, 1], "non-finite value"),
    ("base_link", [0.1, 0.0, 0.0], [0, 0, 0, 1.01], "quaternion norm 1.010000 is not 1 within 0.001"),
    ("hand", [0.1, 0.0, 0.0], [0, 0, 0, 1], "unknown frame 'hand'"),
    # found by the fuzz of tests/test_safety.py: Ruckig could not plan it and the tick raised
    ("torso_link4", [0.0, 0.0, -1e9], [0, 0, 0, 0], r"position 1e\+09 m from its frame's origin is out of range"),
])
def test_bad_pose_targets_are_refused(robot, q, frame, position, quaternion, message):
    with pytest.raises(CommandError, match=message):
        pose_target(robot, q, "left_arm", frame, np.array(position, float), np.array(quaternion, float))


def test_joint_targets_reorder_by_name_and_carry_speed_caps():
    names = [f"torso_joint{i}" for i in (4, 3, 2, 1)]
    target = joint_target(CONFIG, "torso", names, [0.1, -1.0, -1.4, 0.7], [0.5, 0.6, 0.7, 0.8])
    np.testing.assert_allclose(target.positions, [0.7, -1.4, -1.0, 0.1])
    np.testing.assert_allclose(target.velocity_cap, [0.8, 0.7, 0.6, 0.5])
    assert joint_target(CONFIG, "left_arm", [], CONFIG.ready_pose["left_arm"], []).velocity_cap is None


@pytest.mark.parametrize("group, names, positions, velocities, message", [
    ("left_arm", [], [0.0] * 5, [], "5 positions, expected 6"),
    ("left_arm", [], [1.5, 2.9, -2.5, 0, 0, 0], [1.0], "1 velocities, expected none or 6"),
    ("left_arm", ["a", "b", "c", "d", "e", "f"], [1.5, 2.9, -2.5, 0, 0, 0], [], "are not the 6 joints of left_arm"),
    ("left_arm", [], [1.5, 2.9, -2.5, 0, 0, math.nan], [], "non-finite position"),
    ("left_arm", [], [1.5, 2.9, -2.5, 0, 0, 0], [1, 1, 1, 1, 1, 0], "speed caps must be finite and > 0"),
    ("left_arm", [], [1.5, 3.2, -2.5, 0, 0, 0], [], r"left_arm_joint2 = 3.2000 rad is outside \[0.0, 3.1416\]"),
    ("wheels", [], [0, 0, 0], [], "unknown group 'wheels'"),
])
def test_bad_joint_targets_are_refused(group, names, positions, velocities, message):
    with pytest.raises(CommandError, match=message):
        joint_target(CONFIG, group, names, positions, velocities)


def test_target_age():
    check_age(0.0, 100.0, 0.5, "x")  # no stamp: accepted as "now"
    check_age(99.8, 100.0, 0.5, "x")
    with pytest.raises(CommandError, match="stamp is 0.600 s old, older than the allowed 0.5 s"):
        check_age(99.4, 100.0, 0.5, "x")
