"""The hdas_msg package: generated fields equal the driver's spec, and every type crosses real ROS 2."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import rclpy
from hdas_msg.msg import (Bms, ControllerSignal, ControllerSignalStamped, FeedbackStatus, FeedbackStatusDetail,
                          MotorControl)
from hdas_msg.srv import FunctionFrame
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

# INTERFACE.md section 2, field by field and in order (ROS 2 IDL type names).
SPEC = {
    MotorControl: [("header", "std_msgs/Header"), ("name", "string"), ("p_des", "sequence<float>"),
                   ("v_des", "sequence<float>"), ("kp", "sequence<float>"), ("kd", "sequence<float>"),
                   ("t_ff", "sequence<float>"), ("mode", "uint8")],
    FeedbackStatus: [("header", "std_msgs/Header"), ("name_id", "string"),
                     ("errors", "sequence<hdas_msg/FeedbackStatusDetail>")],
    FeedbackStatusDetail: [("name", "string"), ("error_code", "uint32"), ("error_description", "sequence<string>")],
    Bms: [("header", "std_msgs/Header"), ("voltage", "float"), ("current", "float"), ("capital", "float")],
    ControllerSignal: [("left_x_axis", "float"), ("left_y_axis", "float"), ("right_x_axis", "float"),
                       ("right_y_axis", "float"), ("mode", "uint8")],
    ControllerSignalStamped: [("header", "std_msgs/Header"), ("data", "hdas_msg/ControllerSignal")],
    FunctionFrame.Request: [("command", "uint8")],
    FunctionFrame.Response: [("success", "boolean"), ("message", "string")],
}


@pytest.mark.parametrize("msg_type", list(SPEC), ids=lambda t: t.__qualname__)
def test_fields_equal_the_spec(msg_type):
    assert list(msg_type.get_fields_and_field_types().items()) == SPEC[msg_type]


def _samples():
    status = FeedbackStatus(name_id="arm_left")
    status.errors = [FeedbackStatusDetail(name="left_arm_joint2", error_code=9, error_description=["torque"])]
    stamped = ControllerSignalStamped()
    stamped.data = ControllerSignal(left_x_axis=0.5, left_y_axis=-0.25, right_x_axis=1.0, right_y_axis=-1.0, mode=2)
    return [
        MotorControl(name="left", p_des=[0.5, -1.0], v_des=[0.0, 0.25], kp=[140.0, 200.0], kd=[10.0, 50.0],
                     t_ff=[1.5, -2.5], mode=3),
        status,
        FeedbackStatusDetail(name="torso_joint1", error_code=15, error_description=["communication loss", "x"]),
        Bms(voltage=48.5, current=-3.25, capital=87.5),
        ControllerSignal(left_x_axis=0.125, mode=5),
        stamped,
    ]


@pytest.mark.parametrize("sample", _samples(), ids=lambda m: type(m).__name__)
def test_round_trip_between_two_nodes(ros_context, sample):
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    talker = rclpy.create_node("talker", context=ros_context)
    listener = rclpy.create_node("listener", context=ros_context)
    received = []
    topic = f"/test_{type(sample).__name__.lower()}"
    listener.create_subscription(type(sample), topic, received.append, qos)
    publisher = talker.create_publisher(type(sample), topic, qos)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    deadline = time.monotonic() + 10.0
    while not received and time.monotonic() < deadline:
        publisher.publish(sample)
        executor.spin_once(timeout_sec=0.1)
    assert received, f"no {type(sample).__name__} received within 10 s"
    assert received[0] == sample
    talker.destroy_node()
    listener.destroy_node()


def test_service_round_trip(ros_context):
    server_node = rclpy.create_node("function_frame_server", context=ros_context)
    client_node = rclpy.create_node("function_frame_client", context=ros_context)

    def handle(request, response):
        response.success = request.command == 7
        response.message = f"command {request.command}"
        return response

    server_node.create_service(FunctionFrame, "function_frame_left_arm", handle)
    client = client_node.create_client(FunctionFrame, "function_frame_left_arm")
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(server_node)
    executor.add_node(client_node)
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(FunctionFrame.Request(command=7))
    executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.result() == FunctionFrame.Response(success=True, message="command 7")


PUBLISHER_SCRIPT = """
import sys, time, rclpy
from hdas_msg.msg import MotorControl
rclpy.init()
node = rclpy.create_node("motor_control_publisher")
pub = node.create_publisher(MotorControl, "/cross_process_motor_control", 10)
msg = MotorControl(name="right", p_des=[1.0, 2.0, 3.0], v_des=[0.0] * 3, kp=[20.0] * 3, kd=[1.0] * 3,
                   t_ff=[0.5, -0.5, 0.25], mode=1)
deadline = time.monotonic() + 20.0
while time.monotonic() < deadline:
    pub.publish(msg)
    time.sleep(0.05)
"""


def test_motor_control_crosses_processes(ros_context):
    listener = rclpy.create_node("cross_process_listener", context=ros_context)
    received = []
    listener.create_subscription(MotorControl, "/cross_process_motor_control", received.append, 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    publisher = subprocess.Popen([sys.executable, "-c", PUBLISHER_SCRIPT])
    try:
        deadline = time.monotonic() + 20.0
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    finally:
        publisher.kill()
        publisher.wait()
    assert received, "no MotorControl from the other process within 20 s"
    msg = received[0]
    assert (msg.name, list(msg.p_des), list(msg.t_ff), msg.mode) == ("right", [1.0, 2.0, 3.0], [0.5, -0.5, 0.25], 1)
    listener.destroy_node()
