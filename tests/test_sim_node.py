"""The simulated R1's driver side: its own message handling in-process (decoders against messages built by plain
rclpy, encoders against the driver's layouts), its configuration, and the process on the driver's topics: layouts,
rates, the test API and each driver option (QoS, clock offset, missing topics, "disabled" until commanded)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import yaml
from harness import Stack
from hdas_msg.msg import Bms, ControllerSignalStamped, FeedbackStatus, MotorControl
from r1_wbc_msgs.srv import InjectError, SetBattery, SetFeedback, SetSticks
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float32
from std_srvs.srv import SetBool

from r1_wbc.robot.config import ConfigError
from r1_wbc.sim import driver_messages as messages
from r1_wbc.sim.config import DEFAULT_SIM_CONFIG, load_sim_config
from r1_wbc.sim.driver_messages import CommandRejected
from r1_wbc.sim.driver_values import JointReadings, ModuleReadings

JOINT_RATE_HZ = load_sim_config().publish.joint_rate_hz

TOPICS = {
    "/hdas/feedback_arm_left": JointState, "/hdas/feedback_arm_right": JointState,
    "/hdas/feedback_torso": JointState, "/hdas/feedback_chassis": JointState,
    "/hdas/feedback_gripper_left": JointState, "/hdas/feedback_gripper_right": JointState,
    "/hdas/imu_chassis": Imu, "/hdas/imu_torso": Imu, "/hdas/bms": Bms, "/controller": ControllerSignalStamped,
    **{f"/hdas/feedback_status_{g}": FeedbackStatus
       for g in ("arm_left", "arm_right", "torso", "chassis", "gripper_left", "gripper_right")},
}


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


# --- the decoders, against messages built by plain rclpy -----------------------------------------------------

def _wire(msg):
    """``msg`` as it comes off the wire: serialized by rclpy and read back."""
    return deserialize_message(serialize_message(msg), type(msg))


def test_an_arm_command_decodes_to_its_six_joints():
    gains = dict(kp=[140.0, 200.0, 120.0, 20.0, 20.0, 20.0, 5.0], kd=[10.0, 50.0, 5.0, 1.0, 1.0, 0.4, 0.1])
    msg = _wire(MotorControl(p_des=[0.1, 0.2, -0.3, 0.4, 0.5, 0.6, 0.07], v_des=[0.0] * 6 + [1.0],
                             t_ff=[1.5, -2.0, 0.25, 0.0, 0.0, 0.125, 9.0], mode=3, **gains))
    target = messages.decode_motor_control(msg, 6, "/motion_control/control_arm_left", gripper_joint=True)
    np.testing.assert_allclose(target.p_des, [0.1, 0.2, -0.3, 0.4, 0.5, 0.6], rtol=1e-7)  # float32 on the wire
    np.testing.assert_array_equal(target.kp, gains["kp"][:6])
    np.testing.assert_array_equal(target.kd, np.float32(gains["kd"][:6]))
    np.testing.assert_array_equal(target.t_ff, [1.5, -2.0, 0.25, 0.0, 0.0, 0.125])
    assert target.mode == 3 and target.v_des.shape == (6,)
    six = messages.decode_motor_control(_wire(MotorControl(p_des=[0.0] * 6, v_des=[0.0] * 6, kp=[1.0] * 6,
                                                           kd=[0.0] * 6, t_ff=[0.0] * 6)), 6, "arm", True)
    np.testing.assert_array_equal(six.kp, np.ones(6))


def test_chassis_and_stroke_commands_decode():
    targets = messages.decode_chassis_control(_wire(MotorControl(p_des=[0.5, -0.25, 1.5], v_des=[0.75, 0.5, -1.0])),
                                              "/motion_control/control_chassis")
    np.testing.assert_array_equal(targets.steering, [0.5, -0.25, 1.5])
    np.testing.assert_array_equal(targets.wheel_speed, [0.75, 0.5, -1.0])
    assert messages.decode_stroke(_wire(Float32(data=42.5)), "stroke") == 42.5


@pytest.mark.parametrize("msg, joints, reason", [
    (MotorControl(p_des=[0.0] * 3, v_des=[0.0] * 3, kp=[0.0] * 3, kd=[0.0] * 3, t_ff=[0.0] * 3), 4,
     "p_des has 3 entries, the group takes 4"),
    (MotorControl(p_des=[0.0] * 8, v_des=[0.0] * 8, kp=[0.0] * 8, kd=[0.0] * 8, t_ff=[0.0] * 8), 6,
     "p_des has 8 entries, the group takes 6 or 7"),
    (MotorControl(p_des=[0.0] * 6, v_des=[0.0] * 6, t_ff=[0.0] * 6), 6,  # the servo-mode layout: no kp, kd
     "kp has 0 entries, kd has 0 entries, p_des has 6"),
    (MotorControl(p_des=[0.0] * 4, v_des=[0.0] * 4, kp=[0.0] * 4, kd=[0.0] * 4, t_ff=[0.0, math.nan, 0.0, 0.0]), 4,
     "t_ff holds non-finite values at [1]"),
    (MotorControl(p_des=[0.0] * 4, v_des=[math.inf] + [0.0] * 3, kp=[0.0] * 4, kd=[0.0] * 4, t_ff=[0.0] * 4), 4,
     "v_des holds non-finite values at [0]"),
])
def test_a_malformed_motor_command_is_rejected_with_its_reason(msg, joints, reason):
    with pytest.raises(CommandRejected, match=reason.replace("[", r"\[").replace("]", r"\]")):
        messages.decode_motor_control(_wire(msg), joints, "topic", gripper_joint=joints == 6)


def test_malformed_chassis_and_stroke_commands_are_rejected():
    with pytest.raises(CommandRejected, match="v_des has 2 entries, the chassis takes 3"):
        messages.decode_chassis_control(MotorControl(p_des=[0.0] * 3, v_des=[0.0] * 2), "chassis")
    with pytest.raises(CommandRejected, match="p_des holds non-finite"):
        messages.decode_chassis_control(MotorControl(p_des=[0.0, math.nan, 0.0], v_des=[0.0] * 3), "chassis")
    for stroke in (120.0, -1.0, math.nan):
        with pytest.raises(CommandRejected, match="outside"):
            messages.decode_stroke(Float32(data=stroke), "stroke")


# --- the encoders, against the driver's layouts ---------------------------------------------------------------

def test_feedback_messages_have_the_driver_layouts():
    readings = JointReadings(np.arange(6.0), np.arange(6.0) + 10, np.arange(6.0) + 20, 12.25)
    arm = _wire(messages.arm_feedback(readings, 37.0))
    assert list(arm.position) == [0, 1, 2, 3, 4, 5, 37.0] and list(arm.velocity) == [10, 11, 12, 13, 14, 15, 0.0]
    assert list(arm.effort) == [20, 21, 22, 23, 24, 25, 0.0]
    assert (arm.header.stamp.sec, arm.header.stamp.nanosec) == (12, 250_000_000)
    chassis = _wire(messages.chassis_feedback(ModuleReadings(np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]),
                                                             1.0)))
    np.testing.assert_allclose(chassis.position, [0.1, 0.2, 0.3])
    assert list(chassis.velocity) == [1.0, 2.0, 3.0, 0.0, 0.0, 0.0] and list(chassis.effort) == [0.0] * 6
    gripper = _wire(messages.gripper_feedback(55.0, 1.0))
    assert (list(gripper.position), list(gripper.velocity), list(gripper.effort)) == ([55.0], [], [])
    status = _wire(messages.status("torso", {"torso_joint2": 14}, 3.5))
    assert status.name_id == "torso" and [(d.name, d.error_code, list(d.error_description))
                                          for d in status.errors] == [("torso_joint2", 14,
                                                                      ["winding overtemperature"])]
    assert _seconds(messages.stamp(-0.25)) == -0.25 and messages.stamp(1.9999999999).nanosec <= 999_999_999


def test_the_imu_reports_orientation_and_gravity_in_its_own_frame():
    yaw = 2.5  # beyond ±π/2: the quaternion's w stays positive
    rotation = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1.0]])
    imu = messages.imu(rotation, np.array([0.0, 0.0, 0.3]), 0.0, "imu_chassis_link")
    o = imu.orientation
    assert (o.x, o.y, o.z, o.w) == pytest.approx((0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))
    assert imu.linear_acceleration.z == pytest.approx(9.81) and imu.angular_velocity.z == pytest.approx(0.3)
    pitched = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # 90° about y: sensor x points down
    assert messages.imu(pitched, np.zeros(3), 0.0, "f").linear_acceleration.x == pytest.approx(-9.81)


# --- the configuration ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("publish, error", [
    ({"reliability": "sometimes"}, "publish.reliability: Input should be 'reliable' or 'best_effort'"),
    ({"clock_offset": 1e6}, "publish.clock_offset: Input should be less than or equal to 86400"),
    ({"missing": ["feedback_legs"]}, "publish.missing: unknown topic keys ['feedback_legs']"),
    ({"topic_rates": {"feedback_torso": 5000}}, "publish.topic_rates.feedback_torso: Input should be less than or "
                                                "equal to 1000"),
    ({"joint_rate_hz": 0.0}, "publish.joint_rate_hz: Input should be greater than or equal to 0.1"),
])
def test_driver_options_are_validated_naming_file_key_and_range(tmp_path, publish, error):
    data = yaml.safe_load(DEFAULT_SIM_CONFIG.read_text())
    data["publish"].update(publish)
    path = tmp_path / "sim.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as raised:
        load_sim_config(path)
    assert str(raised.value).startswith(f"{path}: {error}")


def test_rates_come_per_topic_group_or_per_topic():
    publish = load_sim_config().publish
    assert (publish.joint_rate_hz, publish.rate("feedback_torso"), publish.rate("feedback_status_torso")) == (
        500.0, 500.0, 10.0)
    tuned = publish.model_copy(update={"topic_rates": {"feedback_gripper_left": 100.0}})
    assert (tuned.rate("feedback_gripper_left"), tuned.rate("feedback_gripper_right")) == (100.0, 500.0)


# --- the process on the driver's topics ----------------------------------------------------------------------

class Recorder:
    """Every message of ``topics`` with its arrival (monotonic s), the observer's ROS time (s) at arrival, and the
    publisher's sequence number (through the observer's drain thread: see ``Stack.drain``)."""

    def __init__(self, stack: Stack, topics: dict = TOPICS, qos: QoSProfile | int = 50) -> None:
        self.messages: dict[str, list[tuple[float, object]]] = {t: [] for t in topics}
        self.ros_time: dict[str, list[float]] = {t: [] for t in topics}
        self.sequence: dict[str, list[tuple[float, int]]] = {t: [] for t in topics}
        clock = stack.node.get_clock()
        for topic, msg_type in topics.items():
            stack.drain(msg_type, topic, qos, lambda m, at, info, t=topic: self._on(t, m, at, info, clock))

    def _on(self, topic: str, msg, at: float, info: dict, clock) -> None:
        self.ros_time[topic].append(clock.now().nanoseconds * 1e-9)
        self.messages[topic].append((at, msg))
        self.sequence[topic].append((at, info["publication_sequence_number"]))

    def count_since(self, topic: str, since: float) -> int:
        return sum(1 for t, _ in self.messages[topic] if t >= since)

    def published_between(self, topic: str, since: float, until: float) -> int:
        """How many messages the driver published on ``topic`` between the first and the last one received in
        ``[since, until]`` (monotonic s), by its sequence numbers: what it sent, whether or not this observer, on a
        loaded machine, read them all."""
        numbers = [n for t, n in self.sequence[topic] if since <= t <= until]
        return numbers[-1] - numbers[0] if numbers else 0

    def last(self, topic: str):
        return self.messages[topic][-1][1]


@pytest.fixture(scope="class")
def sim(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("sim"), controller=False) as stack:
        recorder = Recorder(stack)
        stack.wait_until(lambda: all(recorder.messages[t] for t in TOPICS), 30.0, "every driver topic")
        yield stack, recorder


class TestTheDriverProcess:
    """The simulated driver with the default options."""

    def test_every_topic_has_the_driver_layout(self, sim):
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

    def test_joint_feedback_comes_at_about_its_rate(self, sim):
        _stack, rec = sim
        since = time.monotonic()
        time.sleep(3.0)
        until = time.monotonic()
        # 500 Hz nominal; a shared 2-core machine stalls, so only a loose floor is asserted here. Counted by the
        # driver's sequence numbers: on a loaded machine this observer read a third of them (CI, stop 25).
        assert rec.published_between("/hdas/feedback_torso", since, until) > 0.5 * JOINT_RATE_HZ * 3.0
        assert rec.published_between("/hdas/feedback_status_torso", since, until) > 0.5 * 10 * 3.0
        assert rec.count_since("/hdas/feedback_torso", since) > 0, "and they arrive"

    def test_injected_error_appears_in_the_status_and_clears(self, sim):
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
        stack.wait_until(lambda: not list(rec.last("/hdas/feedback_status_arm_right").errors), 5.0,
                         "the cleared status")

    def test_a_feedback_topic_can_be_stopped_delayed_and_resumed(self, sim):
        stack, rec = sim
        topic = "/hdas/feedback_arm_left"
        assert stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="feedback_arm_left",
                                                                               enabled=False)).success
        time.sleep(0.3)
        since = time.monotonic()
        time.sleep(1.0)
        assert rec.count_since(topic, since) == 0
        assert rec.count_since("/hdas/feedback_arm_right", since) > 0
        requested = time.monotonic()  # (before the call: its answer may take a while to come back under load)
        stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="feedback_arm_left", enabled=True,
                                                                         delay=0.3))
        stack.wait_until(lambda: rec.count_since(topic, requested) > 0, 5.0, "the resumed topic")
        first = min(t for t, _msg in rec.messages[topic] if t >= requested)
        assert first - requested >= 0.3  # the first message comes after the added delay
        stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="feedback_arm_left", enabled=True))
        refused = stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="nope", enabled=True))
        assert not refused.success and "unknown topic key 'nope'" in refused.message

    def test_remote_control_mode_switches_the_controller_topic(self, sim):
        stack, rec = sim
        assert stack.call(SetBool, "/sim/remote_control", SetBool.Request(data=True)).success
        stack.wait_until(lambda: rec.last("/controller").data.mode == 2, 5.0, "mode 2")
        assert stack.call(SetBool, "/sim/remote_control", SetBool.Request(data=False)).success
        stack.wait_until(lambda: rec.last("/controller").data.mode == 5, 5.0, "mode 5")

    def test_the_sticks_and_the_battery_are_set_through_the_test_api(self, sim):
        stack, rec = sim
        request = SetSticks.Request(left_x_axis=0.25, left_y_axis=-1.0, right_x_axis=0.5, right_y_axis=0.0)
        assert stack.call(SetSticks, "/sim/set_sticks", request).success
        stack.wait_until(lambda: rec.last("/controller").data.left_y_axis == -1.0, 5.0, "the sticks")
        data = rec.last("/controller").data
        assert (data.left_x_axis, data.right_x_axis, data.right_y_axis) == (0.25, 0.5, 0.0)
        assert not stack.call(SetSticks, "/sim/set_sticks", SetSticks.Request(left_x_axis=float("nan"))).success
        assert stack.call(SetSticks, "/sim/set_sticks", SetSticks.Request()).success
        assert stack.call(SetBattery, "/sim/set_battery", SetBattery.Request(charge=12.5)).success
        stack.wait_until(lambda: abs(rec.last("/hdas/bms").capital - 12.5) < 0.1, 5.0, "the battery at 12.5 %")
        refused = stack.call(SetBattery, "/sim/set_battery", SetBattery.Request(charge=120.0))
        assert not refused.success and "outside 0..100" in refused.message
        assert stack.call(SetBattery, "/sim/set_battery", SetBattery.Request(charge=90.0)).success

    def test_malformed_commands_are_rejected_and_change_nothing(self, sim):
        stack, rec = sim
        publisher = stack.node.create_publisher(MotorControl, "/motion_control/control_torso", 10)
        bad = MotorControl(p_des=[0.0, 0.0, 0.0], v_des=[0.0] * 3, kp=[0.0] * 3, kd=[0.0] * 3, t_ff=[0.0] * 3)
        for _ in range(20):
            publisher.publish(bad)
            time.sleep(0.02)
        stack.wait_until(lambda: "p_des has 3 entries, the group takes 4" in stack.log("sim"), 5.0, "the rejection log")
        # Still on its stand: a rejected command does not lift the torso off it.
        np.testing.assert_allclose(rec.last("/hdas/feedback_torso").position, [0.7494, -1.5035, -1.1, 0.0], atol=1e-3)
        stack.node.destroy_publisher(publisher)


# --- the driver options, all in one simulated driver ---------------------------------------------------------

OPTIONS = {"publish": {"reliability": "best_effort", "clock_offset": 3.0, "missing": ["feedback_gripper_left"],
                       "disabled_until_commanded": True}}
WATCHED = {t: TOPICS[t] for t in ("/hdas/feedback_torso", "/hdas/feedback_gripper_left",
                                  "/hdas/feedback_gripper_right", "/hdas/imu_chassis", "/hdas/bms", "/controller",
                                  *(f"/hdas/feedback_status_{g}" for g in ("arm_left", "torso", "chassis",
                                                                           "gripper_right")))}
BEST_EFFORT = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


def _disabled(recorder: Recorder, group: str, since: float = 0.0) -> list[tuple[str, int]] | None:
    """The entries of the group's latest status received after ``since`` (None: none yet)."""
    received = [(t, m) for t, m in recorder.messages[f"/hdas/feedback_status_{group}"] if t >= since]
    return [(d.name, d.error_code) for d in received[-1][1].errors] if received else None


@pytest.fixture(scope="class")
def options(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("sim_options"), controller=False, sim_overrides=OPTIONS) as stack:
        best_effort = Recorder(stack, WATCHED, BEST_EFFORT)
        reliable = Recorder(stack, {t: WATCHED[t] for t in ("/hdas/feedback_torso", "/hdas/feedback_status_torso")},
                            RELIABLE)
        stack.wait_until(lambda: all(best_effort.messages[t] for t in WATCHED if t != "/hdas/feedback_gripper_left"),
                         30.0, "every published driver topic on a best-effort subscription")
        yield stack, best_effort, reliable


class TestDriverOptions:
    """One simulated driver with every option set: best-effort QoS, a 3 s clock offset, the left gripper's
    feedback missing, groups "disabled" until their first command."""

    def test_best_effort_feedback_reaches_a_best_effort_subscriber_and_not_a_reliable_one(self, options):
        stack, best_effort, reliable = options
        topic = "/hdas/feedback_torso"
        (info,) = stack.node.get_publishers_info_by_topic(topic)
        assert info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        since = time.monotonic()
        stack.wait_until(lambda: best_effort.count_since(topic, since + 1.0) > 0, 10.0, "a second of feedback")
        assert not reliable.messages[topic] and not reliable.messages["/hdas/feedback_status_torso"]

    def test_the_clock_offset_shows_in_every_stamp(self, options):
        _stack, best_effort, _reliable = options
        for topic in WATCHED:
            if topic == "/hdas/feedback_gripper_left":
                continue
            # stamp − our clock at arrival: the offset less the latency (a stall makes it smaller, never larger)
            ahead = max(_seconds(msg.header.stamp) - arrived
                        for (_t, msg), arrived in zip(best_effort.messages[topic], best_effort.ros_time[topic]))
            assert 2.0 < ahead < 3.05, (topic, ahead)

    def test_a_missing_topic_is_never_published(self, options):
        stack, best_effort, _reliable = options
        assert stack.node.count_publishers("/hdas/feedback_gripper_right") == 1  # the graph is known
        assert stack.node.count_publishers("/hdas/feedback_gripper_left") == 0
        assert not best_effort.messages["/hdas/feedback_gripper_left"]
        refused = stack.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic="feedback_gripper_left",
                                                                                   enabled=True))
        assert not refused.success and "not published by this driver" in refused.message

    def test_groups_are_reported_disabled_until_their_first_valid_command(self, options):
        stack, best_effort, _reliable = options
        assert _disabled(best_effort, "torso") == [(f"torso_joint{i}", 1) for i in range(1, 5)]
        assert _disabled(best_effort, "chassis") == [(f"steer_motor_joint{i}", 1) for i in range(1, 4)]
        assert _disabled(best_effort, "gripper_right") == [("right_gripper", 1)]
        assert best_effort.messages["/hdas/feedback_status_torso"][-1][1].errors[0].error_description == ["disabled"]
        torso = stack.node.create_publisher(MotorControl, "/motion_control/control_torso", 10)
        stroke = stack.node.create_publisher(Float32, "/motion_control/position_control_gripper_right", 10)
        # A malformed command is no first command.
        bad = MotorControl(p_des=[0.0] * 4, v_des=[0.0] * 4, kp=[0.0] * 4, kd=[0.0] * 4, t_ff=[math.nan] * 4)
        stack.wait_until(lambda: torso.publish(bad) or "t_ff holds non-finite values" in stack.log("sim"), 10.0,
                         "the rejection")
        since = time.monotonic()
        stack.wait_until(lambda: _disabled(best_effort, "torso", since) is not None, 5.0, "a later torso status")
        assert len(_disabled(best_effort, "torso", since)) == 4
        # The first valid commands clear their own groups' entries, and only theirs.
        pose = list(best_effort.messages["/hdas/feedback_torso"][-1][1].position)
        hold = MotorControl(p_des=pose, v_des=[0.0] * 4, kp=[2000.0] * 4, kd=[100.0] * 4, t_ff=[0.0] * 4)

        def commanded() -> bool:
            torso.publish(hold)
            stroke.publish(Float32(data=30.0))
            return _disabled(best_effort, "torso") == [] == _disabled(best_effort, "gripper_right")

        stack.wait_until(commanded, 10.0, "the cleared statuses")
        assert len(_disabled(best_effort, "arm_left")) == 6 and len(_disabled(best_effort, "chassis")) == 3
        stack.node.destroy_publisher(torso)
        stack.node.destroy_publisher(stroke)
