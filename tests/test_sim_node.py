"""The simulated R1 as a process on the driver's topics: layouts, rates, and its test API."""

from __future__ import annotations

import time

import numpy as np
import pytest
from harness import Stack
from hdas_msg.msg import Bms, ControllerSignalStamped, FeedbackStatus
from r1_wbc_msgs.srv import InjectError, SetFeedback
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import SetBool

TOPICS = {
    "/hdas/feedback_arm_left": JointState, "/hdas/feedback_arm_right": JointState,
    "/hdas/feedback_torso": JointState, "/hdas/feedback_chassis": JointState,
    "/hdas/feedback_gripper_left": JointState, "/hdas/feedback_gripper_right": JointState,
    "/hdas/imu_chassis": Imu, "/hdas/imu_torso": Imu, "/hdas/bms": Bms, "/controller": ControllerSignalStamped,
    **{f"/hdas/feedback_status_{g}": FeedbackStatus
       for g in ("arm_left", "arm_right", "torso", "chassis", "gripper_left", "gripper_right")},
}


class Recorder:
    def __init__(self, stack: Stack) -> None:
        self.messages: dict[str, list[tuple[float, object]]] = {t: [] for t in TOPICS}
        for topic, msg_type in TOPICS.items():
            stack.node.create_subscription(msg_type, topic,
                                           lambda m, t=topic: self.messages[t].append((time.monotonic(), m)), 50)

    def count_since(self, topic: str, since: float) -> int:
        return sum(1 for t, _ in self.messages[topic] if t >= since)

    def last(self, topic: str):
        return self.messages[topic][-1][1]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("sim"), controller=False) as stack:
        recorder = Recorder(stack)
        stack.wait_until(lambda: all(recorder.messages[t] for t in TOPICS), 30.0, "every driver topic")
        yield stack, recorder


def test_every_topic_has_the_driver_layout(sim):
    _stack, rec = sim
    arm = rec.last("/hdas/feedback_arm_left")
    assert (len(arm.position), len(arm.velocity), len(arm.effort)) == (7, 7, 7)
    np.testing.assert_allclose(arm.position[:6], [1.56, 2.94, -2.54, 0.0, 0.0, 0.0], atol=1e-3)
    torso = rec.last("/hdas/feedback_torso")
    assert (len(torso.position), len(torso.velocity)) == (4, 4)
    chassis = rec.last("/hdas/feedback_chassis")
    assert (len(chassis.position), len(chassis.velocity), list(chassis.effort)) == (3, 6, [0.0] * 6)
    assert len(rec.last("/hdas/feedback_gripper_left").position) == 1
    assert rec.last("/controller").data.mode == 5
    bms = rec.last("/hdas/bms")
    assert 42.0 < bms.voltage < 54.6 and 0.0 < bms.capital <= 95.0 and bms.current > 0.0
    imu = rec.last("/hdas/imu_chassis")
    assert imu.linear_acceleration.z == pytest.approx(9.81) and imu.orientation.w == pytest.approx(1.0)
    for group in ("arm_left", "torso", "chassis"):
        assert list(rec.last(f"/hdas/feedback_status_{group}").errors) == []


def test_joint_feedback_comes_at_about_its_rate(sim):
    _stack, rec = sim
    since = time.monotonic()
    time.sleep(3.0)
    # 200 Hz nominal; a shared 2-core machine stalls, so only a loose floor is asserted here.
    assert rec.count_since("/hdas/feedback_torso", since) > 0.5 * 200 * 3.0
    assert rec.count_since("/hdas/feedback_status_torso", since) > 0.5 * 10 * 3.0


def test_injected_error_appears_in_the_status_and_clears(sim):
    stack, rec = sim
    response = stack.call(InjectError, "/sim/inject_error",
                          InjectError.Request(group="arm_right", joint="right_arm_joint4", error_code=14))
    assert response.success and "winding overtemperature" in response.message
    stack.wait_until(lambda: list(rec.last("/hdas/feedback_status_arm_right").errors), 5.0, "the error status")
    detail = rec.last("/hdas/feedback_status_arm_right").errors[0]
    assert (detail.name, detail.error_code, list(detail.error_description)) == (
        "right_arm_joint4", 14, ["winding overtemperature"])
    bad = stack.call(InjectError, "/sim/inject_error", InjectError.Request(group="leg", error_code=2))
    assert not bad.success and "unknown group 'leg'" in bad.message
    stack.call(InjectError, "/sim/inject_error",
               InjectError.Request(group="arm_right", joint="right_arm_joint4", error_code=0))
    stack.wait_until(lambda: not list(rec.last("/hdas/feedback_status_arm_right").errors), 5.0, "the cleared status")


def test_a_feedback_topic_can_be_stopped_delayed_and_resumed(sim):
    stack, rec = sim
    topic = "/hdas/feedback_arm_left"
    assert stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="feedback_arm_left",
                                                                           enabled=False)).success
    time.sleep(0.3)
    since = time.monotonic()
    time.sleep(1.0)
    assert rec.count_since(topic, since) == 0
    assert rec.count_since("/hdas/feedback_arm_right", since) > 0
    stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="feedback_arm_left", enabled=True,
                                                                     delay=0.3))
    resumed = time.monotonic()
    stack.wait_until(lambda: rec.count_since(topic, resumed) > 0, 5.0, "the resumed topic")
    assert rec.messages[topic][-1][0] - resumed >= 0.25  # the first message comes after the added delay
    stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="feedback_arm_left", enabled=True))
    refused = stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="nope", enabled=True))
    assert not refused.success and "unknown topic key 'nope'" in refused.message


def test_remote_control_mode_switches_the_controller_topic(sim):
    stack, rec = sim
    assert stack.call(SetBool, "/sim/remote_control", SetBool.Request(data=True)).success
    stack.wait_until(lambda: rec.last("/controller").data.mode == 2, 5.0, "mode 2")
    assert stack.call(SetBool, "/sim/remote_control", SetBool.Request(data=False)).success
    stack.wait_until(lambda: rec.last("/controller").data.mode == 5, 5.0, "mode 5")


def test_malformed_commands_are_rejected_and_change_nothing(sim):
    stack, rec = sim
    from hdas_msg.msg import MotorControl

    publisher = stack.node.create_publisher(MotorControl, "/motion_control/control_torso", 10)
    bad = MotorControl(p_des=[0.0, 0.0, 0.0], v_des=[0.0] * 3, kp=[0.0] * 3, kd=[0.0] * 3, t_ff=[0.0] * 3)
    for _ in range(20):
        publisher.publish(bad)
        time.sleep(0.02)
    stack.wait_until(lambda: "p_des has 3 entries, expected 4" in stack.log("sim"), 5.0, "the rejection log")
    # Still on its stand: a rejected command does not lift the torso off it.
    np.testing.assert_allclose(rec.last("/hdas/feedback_torso").position, [0.7494, -1.5035, -1.1, 0.0], atol=1e-3)
    stack.node.destroy_publisher(publisher)
