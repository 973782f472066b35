"""Drivers as they may be, over real ROS 2 against the simulated R1 with its driver options: a clock seconds off
and best-effort feedback, a topic the driver does not publish, motors listed as disabled until commanded. Each
test has a stack of its own (a simulator configured for it)."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState

from harness import Stack
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import MOTOR_GROUPS
from test_e2e_clients import JOINT_TOPICS, REACHED, joints_msg

CONFIG = load_config()
READY = {group: np.array(CONFIG.ready_pose[group]) for group in MOTOR_GROUPS}
# --- a driver as it may be: its clock off, best-effort feedback, a topic missing, motors disabled at start ----

def test_a_best_effort_driver_three_seconds_ahead_is_held_and_followed(tmp_path):
    """The driver's clock 3 s ahead of ours and its feedback best-effort: the controller starts, holds, follows a
    joint target, and the status shows the offset."""
    with Stack(tmp_path, sim_overrides={"publish": {"reliability": "best_effort", "clock_offset": 3.0}}) as stack:
        stack.wait_for_commands()
        stack.wait_until(lambda: stack.controller_status is not None and stack.controller_status.commanding, 30.0,
                         "the controller commanding")
        assert all(stack.group(g).safety_state == "ok" for g in MOTOR_GROUPS), [stack.group(g) for g in MOTOR_GROUPS]
        goal = READY["left_arm"] + np.array([0.3, -0.2, 0.2, 0.3, 0.2, 0.3])
        stack.publish(JointState, JOINT_TOPICS["left_arm"], joints_msg(goal))
        stack.wait_until(lambda: np.abs(stack.positions("left_arm") - goal).max() < REACHED, 30.0, "the joint goal")
        offset = stack.controller_status.driver_clock_offset
        assert -3.1 < offset < -2.9, f"the status shows a driver clock offset of {offset:.3f} s, not about -3 s"


def test_with_a_gripper_feedback_missing_the_arms_and_torso_hold_and_move(tmp_path):
    with Stack(tmp_path, sim_overrides={"publish": {"missing": ["feedback_gripper_left"]}}) as stack:
        stack.wait_until(lambda: all(stack.commands[g] and stack.feedback[g] for g in MOTOR_GROUPS), 30.0,
                         "commands and feedback for torso and arms")
        stack.wait_until(lambda: stack.controller_status is not None and stack.controller_status.commanding, 10.0,
                         "the status")
        assert list(stack.controller_status.missing) == ["left_gripper"]
        goal = READY["torso"] + np.array([0.05, -0.05, 0.05, 0.1])
        stack.publish(JointState, JOINT_TOPICS["torso"], joints_msg(goal))
        stack.wait_until(lambda: np.abs(stack.positions("torso") - goal).max() < REACHED, 30.0, "the torso goal")
        assert all(stack.group(g).safety_state == "ok" for g in MOTOR_GROUPS)


def test_motors_disabled_until_commanded_are_reported_not_latched(tmp_path):
    """A driver that lists every joint as disabled (code 1) until its first command: the controller commands, the
    driver enables, and nothing is latched as a fault (no reset needed)."""
    with Stack(tmp_path, sim_overrides={"publish": {"disabled_until_commanded": True}}) as stack:
        stack.wait_for_commands()
        stack.wait_until(lambda: all(stack.group(g).safety_state == "ok" for g in MOTOR_GROUPS), 30.0,
                         "every group enabled and ok")
        assert not any(stack.group(g).driver_error for g in MOTOR_GROUPS)
        assert "disabled" in stack.log("controller")  # it was reported
        goal = READY["right_arm"] + np.array([-0.3, -0.2, 0.2, -0.3, 0.2, -0.3])
        stack.publish(JointState, JOINT_TOPICS["right_arm"], joints_msg(goal))
        stack.wait_until(lambda: np.abs(stack.positions("right_arm") - goal).max() < REACHED, 30.0, "the goal")


def test_feedback_topics_that_are_published_but_deliver_nothing_are_reported(tmp_path):
    """A driver whose topics are on the graph but whose messages never arrive (as Fast DDS's shared memory can
    leave a controller restarted after a crash, eProsima/Fast-DDS#5053): the controller commands nothing and,
    after STARVED_AFTER s, says which topics are published without delivering, and what to do."""
    with Stack(tmp_path, sim=False) as stack:
        for topic in ("/hdas/feedback_torso", "/hdas/feedback_arm_left"):  # publishers that never publish
            stack.node.create_publisher(JointState, topic, 10)
        stack.wait_until(lambda: "published on the graph, but nothing has arrived" in stack.log("controller"), 60.0,
                         "the controller's report of the silent feedback topics")
        line = next(line for line in stack.log("controller").splitlines() if "nothing has arrived" in line)
        assert "/hdas/feedback_torso" in line and "/hdas/feedback_arm_left" in line
        assert "/hdas/feedback_arm_right" not in line  # nobody publishes it: plainly missing, not starved
        assert "Fast-DDS#5053" in line and "restart the driver" in line
        assert not any(stack.commands[g] for g in MOTOR_GROUPS), "nothing is commanded without feedback"
