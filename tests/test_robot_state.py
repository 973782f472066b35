"""The robot state publisher's joint values (r1_wbc/ros/robot_state.py) from a controller's state, in process; and
the tf2_msgs built here against the upstream type."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import rclpy

from r1_wbc.base.odometry import Odometry
from r1_wbc.control.state import ChassisFeedback, JointFeedback, RobotState
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GROUP_JOINTS, RobotModel
from r1_wbc.ros.robot_state import RobotStatePublisher

ROBOT = RobotModel()
CONFIG = load_config(model=ROBOT)
UPSTREAM_TF_MESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"  # ROS 2 Jazzy


def _feedback(n: int, base: float) -> JointFeedback:
    return JointFeedback(base + 0.1 * np.arange(n), -np.arange(n) * 0.01, np.arange(n) * 0.5, 1.0)


def test_joint_values_from_the_feedback_strokes_and_wheel_speeds(ros_context):
    node = rclpy.create_node("robot_state_test", context=ros_context)
    try:
        publisher = RobotStatePublisher(node, ROBOT, CONFIG)
        names = publisher.tree.moving_names
        state = RobotState(ROBOT)
        for group, base in (("torso", 0.5), ("left_arm", 1.0), ("right_arm", -1.0)):
            state.update_joints(group, _feedback(ROBOT.group_size(group), base), 0.0)
        state.update_stroke("left_gripper", 60.0, 0.0)
        speeds = np.array([0.14, -0.07, 0.35])  # m/s at the rim
        odometry = Odometry()
        for stamp in (10.0, 10.02, 10.05):
            state.update_chassis(ChassisFeedback(np.array([0.1, -0.2, 0.3]), speeds, stamp), 0.0)
            position, velocity, effort = publisher.joint_values(publisher.take(state, odometry, stamp))

        def value(array, joint):
            return array[names.index(joint)]

        for group in ("torso", "left_arm", "right_arm"):
            feedback = state.joints[group]
            for i, joint in enumerate(GROUP_JOINTS[group]):
                assert (value(position, joint), value(velocity, joint), value(effort, joint)) == (
                    feedback.position[i], feedback.velocity[i], feedback.effort[i])
        assert value(position, "left_gripper_finger_joint1") == value(position, "left_gripper_finger_joint2") == 0.03
        assert value(position, "right_gripper_finger_joint1") == 0.0  # not heard from yet
        assert [value(position, j) for j in GROUP_JOINTS["steering"]] == [0.1, -0.2, 0.3]
        radius = CONFIG.chassis.wheel_radius
        np.testing.assert_allclose([value(position, j) for j in GROUP_JOINTS["wheels"]], speeds / radius * 0.05)
        np.testing.assert_allclose([value(velocity, j) for j in GROUP_JOINTS["wheels"]], speeds / radius)
    finally:
        node.destroy_node()


def test_the_tf_message_built_here_is_the_upstream_type():
    description = json.loads((Path(sys.prefix) / "share" / "tf2_msgs" / "msg" / "TFMessage.json").read_text())
    hashes = {entry["type_name"]: entry["hash_string"] for entry in description["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == UPSTREAM_TF_MESSAGE_HASH
