"""The planner over real ROS 2 (``r1-wbc planner``) beside the controller and the simulated R1: ``/r1_wbc/check_reach``
answers from the controller's ``/joint_states``, its configurations are checked with Pinocchio here, and nothing
moves while it plans."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped
from r1_wbc_msgs.srv import CheckReach

from harness import Stack
from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.planning.sampling import HoldableSampler, ready_configuration
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GRIPPER_FRAMES, TORSO_FRAME, RobotModel, matrix_quaternion

CONFIG = load_config()
ROBOT = RobotModel()
TIMEOUT = 60.0  # s for an answer (the planner's first search builds its problem)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("planning")) as stack:
        stack.wait_for_commands()
        stack.start_process("planner", "planner", "--config", str(stack.config_path), "--no-compile")
        # Synchronised on the planner's state: its service is up before its first /joint_states has arrived (and
        # answers "no /joint_states yet" then, as it should; CI once ran the module in that second).
        stack.wait_until(lambda: not stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request(),
                                                timeout=TIMEOUT).message.startswith("no /joint_states yet"),
                         TIMEOUT, "the planner's first /joint_states")
        yield stack


def pose_stamped(pose: pin.SE3, frame: str, position_only: bool = False) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pose.translation)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (0.0, 0.0, 0.0, 0.0) if position_only else matrix_quaternion(pose.rotation)
    return msg


def hard_target() -> dict[str, pin.SE3]:
    """Both hands' poses (base_link) of a holdable configuration with the left hand 25 cm behind its ready place."""
    start = ready_configuration(ROBOT, CONFIG)
    ready_x = ROBOT.frame_pose(start, GRIPPER_FRAMES["left_arm"]).translation[0]
    sampler = HoldableSampler(ROBOT, CONFIG, SelfCollisions(ROBOT, [("left_gripper_link", "base_link")]))
    q = sampler.draw(np.random.default_rng(11), start,
                     lambda q: ROBOT.frame_pose(q, GRIPPER_FRAMES["left_arm"]).translation[0] < ready_x - 0.25)
    return {arm: ROBOT.frame_pose(q, frame) for arm, frame in GRIPPER_FRAMES.items()}


def test_check_reach_answers_with_a_configuration_that_reaches_and_nothing_moves(stack):
    poses = hard_target()
    measured = stack.configuration()
    torso = ROBOT.frame_pose(measured, TORSO_FRAME)
    request = CheckReach.Request(left=pose_stamped(poses["left_arm"], "base_link"),
                                 right=pose_stamped(torso.actInv(poses["right_arm"]), TORSO_FRAME))
    hands_before = {arm: stack.hand_position(arm) for arm in GRIPPER_FRAMES}
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", request, timeout=TIMEOUT)
    assert answer.reachable, answer.message
    assert answer.message == "reached" and list(answer.arms) == ["left_arm", "right_arm"]
    # the configuration, checked here with Pinocchio: the hands where asked, within the ranges
    q = measured.copy()
    names = list(ROBOT.model.names)
    for joint, value in zip(answer.joint_names, answer.positions):
        q[ROBOT.model.joints[names.index(joint)].idx_q] = value
    for arm, frame in GRIPPER_FRAMES.items():
        reached = ROBOT.frame_pose(q, frame)
        assert np.linalg.norm(reached.translation - poses[arm].translation) < 0.004, arm
        assert np.linalg.norm(pin.log3(poses[arm].rotation.T @ reached.rotation)) < np.radians(2.0), arm
    for group in ("torso", "left_arm", "right_arm"):
        section, values = CONFIG.group(group), ROBOT.get_group(q, group)
        assert np.all(values >= section.array("position_lower")) and np.all(values <= section.array("position_upper"))
    assert answer.clearance >= CONFIG.ik.collision_margin - 1e-3
    # nothing moved: the hands where they were (the controller holds)
    for arm, before in hands_before.items():
        assert np.linalg.norm(stack.hand_position(arm) - before) < 0.002, arm


def test_an_unreachable_target_is_answered_with_its_residual(stack):
    far = pin.SE3(np.eye(3), np.array([2.5, 0.3, 1.0]))
    answer = stack.call(CheckReach, "/r1_wbc/check_reach",
                        CheckReach.Request(left=pose_stamped(far, "base_link", position_only=True)), timeout=TIMEOUT)
    assert not answer.reachable
    assert "left_arm unreachable by" in answer.message and answer.position_error[0] > 1.0
    assert len(answer.positions) == 16  # the nearest configuration found


def test_malformed_requests_are_refused_with_what_was_wrong(stack):
    pose = pin.SE3(np.eye(3), np.array([0.4, 0.2, 1.0]))
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request(left=pose_stamped(pose, "map")))
    assert not answer.reachable and answer.message.startswith("refused: left_arm target in frame 'map'")
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request())
    assert answer.message.startswith("refused: no target")
    bad = pose_stamped(pose, "base_link")
    bad.pose.orientation.x = 0.7  # not a unit quaternion
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request(right=bad))
    assert answer.message.startswith("refused: right_arm target orientation is not a unit quaternion")
