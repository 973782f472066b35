"""``r1-wbc record``'s node in-process over real rclpy: every message a driver-like publisher sends is in the
recording, in order, whatever the machine's load (the demo's end-to-end recording can only check that the topics
are there, since a stalled simulator publishes less).

Synchronised on state: the publishers wait for the recorder's subscriptions, the test for the recorder's count."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from r1_wbc.ros.recorder import RecorderNode

RATE_HZ = 500.0  # the simulated driver's joint feedback rate
COUNT = 1000


def _wait(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


def _publish_paced(publisher, count: int, rate_hz: float) -> None:
    """``count`` feedback messages on a schedule of absolute deadlines, message ``i`` stamped ``i / rate_hz``."""
    start = time.monotonic()
    for i in range(count):
        msg = JointState(name=["j1"], position=[float(i)])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round(i * 1e9 / rate_hz), 1_000_000_000)
        publisher.publish(msg)
        delay = start + (i + 1) / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def test_every_message_of_a_500_hz_driver_topic_is_recorded_in_order(ros_context, tmp_path):
    path = tmp_path / "recording.mcap"
    driver = rclpy.create_node("driver_like_publisher", context=ros_context)
    reliable = driver.create_publisher(JointState, "/hdas/feedback_arm_left", 10)
    best_effort = driver.create_publisher(JointState, "/hdas/feedback_arm_right",
                                          QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    latched = driver.create_publisher(String, "/robot_description",
                                      QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    latched.publish(String(data="<robot/>"))  # before the recorder exists, as the controller's description is
    recorder = RecorderNode(path, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(recorder)
    spinning = True

    def spin():
        while spinning:
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        _wait(lambda: reliable.get_subscription_count() and best_effort.get_subscription_count(), 10.0,
              "the recorder's subscriptions")
        _publish_paced(reliable, COUNT, RATE_HZ)
        _publish_paced(best_effort, 50, RATE_HZ)
        _wait(lambda: recorder.messages >= COUNT + 1, 30.0, f"{COUNT + 1} recorded messages")
    finally:
        spinning = False
        spinner.join(timeout=5)
        recorder.stop()
        recorder.destroy_node()
        driver.destroy_node()

    with open(path, "rb") as stream:
        decoded = [(channel.topic, msg) for _s, channel, _m, msg
                   in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    left = [msg for topic, msg in decoded if topic == "/hdas/feedback_arm_left"]
    assert [msg.position[0] for msg in left] == [float(i) for i in range(COUNT)]
    stamps = [msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec for msg in left]
    assert (COUNT - 1) / (stamps[-1] - stamps[0]) == pytest.approx(RATE_HZ)
    # A best-effort publisher matches only a best-effort subscription: the recorder chose one.
    assert any(topic == "/hdas/feedback_arm_right" for topic, _msg in decoded)
    assert [msg.data for topic, msg in decoded if topic == "/robot_description"] == ["<robot/>"]
