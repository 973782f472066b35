"""The codec: driver messages to core values and back, and clear errors for malformed messages."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hdas_msg.msg import MotorControl
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32
from tf2_msgs.msg import TFMessage

from r1_wbc.control.state import ChassisCommand, ChassisFeedback, JointFeedback, MotorCommand, StatusReport
from r1_wbc.ros import codec


def test_arm_feedback_round_trip():
    feedback = JointFeedback(np.arange(6) * 0.1, np.arange(6) * -0.2, np.arange(6) * 0.5, 12.25)
    msg = codec.encode_arm_feedback(feedback, gripper_joint=42.0)
    assert len(msg.position) == 7 and msg.position[6] == 42.0
    decoded, gripper = codec.decode_arm_feedback(msg)
    np.testing.assert_allclose(decoded.position, feedback.position)
    np.testing.assert_allclose(decoded.velocity, feedback.velocity)
    np.testing.assert_allclose(decoded.effort, feedback.effort)
    assert decoded.stamp == pytest.approx(12.25) and gripper == 42.0


def test_torso_chassis_gripper_round_trip():
    torso = JointFeedback(np.array([0.7, -1.5, -1.1, 0.0]), np.zeros(4), np.zeros(4), 3.5)
    decoded = codec.decode_torso_feedback(codec.encode_torso_feedback(torso))
    np.testing.assert_allclose(decoded.position, torso.position)
    chassis = ChassisFeedback(np.array([0.1, -0.2, 1.5]), np.array([0.5, 0.6, -0.7]), 1.0)
    msg = codec.encode_chassis_feedback(chassis)
    assert list(msg.velocity[3:]) == [0.0, 0.0, 0.0] and len(msg.effort) == 6
    decoded_chassis = codec.decode_chassis_feedback(msg)
    np.testing.assert_allclose(decoded_chassis.steering, chassis.steering)
    np.testing.assert_allclose(decoded_chassis.wheel_speed, chassis.wheel_speed)
    assert codec.decode_gripper_feedback(codec.encode_gripper_feedback(55.5, 0.0)) == 55.5


def test_motor_command_round_trip():
    command = MotorCommand(np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), np.zeros(6), np.full(6, 20.0),
                           np.ones(6), np.array([0.5, -1.0, 0.25, 0.0, 0.0, 0.125]), mode=2)
    msg = codec.encode_motor_command(command, stamp=7.5, name="left")
    decoded = codec.decode_motor_command(msg, joints=6, optional_extra=1)
    for key in ("p_des", "v_des", "kp", "kd", "t_ff"):
        np.testing.assert_allclose(getattr(decoded, key), getattr(command, key))
    assert decoded.mode == 2 and codec.stamp_to_seconds(msg.header.stamp) == pytest.approx(7.5)


def test_arm_command_with_gripper_entry_drops_it():
    msg = codec.encode_motor_command(MotorCommand(*(np.arange(7.0) for _ in range(5))), 0.0)
    assert len(codec.decode_motor_command(msg, joints=6, optional_extra=1).p_des) == 6


def test_chassis_command_and_stroke_round_trip():
    command = ChassisCommand(np.array([0.1, 0.2, -0.3]), np.array([1.0, -1.0, 0.5]))
    decoded = codec.decode_chassis_command(codec.encode_chassis_command(command, 0.0))
    np.testing.assert_allclose(decoded.steering, command.steering, rtol=1e-6)
    np.testing.assert_allclose(decoded.wheel_speed, command.wheel_speed, rtol=1e-6)
    assert codec.decode_stroke(codec.encode_stroke(30.0)) == 30.0


def test_status_round_trip():
    report = StatusReport("arm_left", {"left_arm_joint3": 9, "left_arm_joint5": 1}, 2.0)
    msg = codec.encode_status(report, {1: "disabled", 9: "torque limit exceeded"})
    assert [(e.name, e.error_code, list(e.error_description)) for e in msg.errors] == [
        ("left_arm_joint3", 9, ["torque limit exceeded"]), ("left_arm_joint5", 1, ["disabled"])]
    assert codec.decode_status(msg, "arm_left").errors == {"left_arm_joint3": 9, "left_arm_joint5": 1}
    assert codec.decode_status(codec.encode_status(StatusReport("torso"), {}), "torso").errors == {}


def test_stamp_conversion():
    for seconds in (0.0, 1.5, 1e9 + 0.999999999):
        assert codec.stamp_to_seconds(codec.seconds_to_stamp(seconds)) == pytest.approx(seconds, abs=1e-9)


def test_wrong_lengths_are_named():
    msg = codec.encode_joint_state([0.0] * 6, [0.0] * 7, [], 0.0)
    with pytest.raises(codec.CodecError, match=r"left: position has 6 entries, expected 7 \[J1..J6, gripper_joint\]"):
        codec.decode_arm_feedback(msg, "left")
    with pytest.raises(codec.CodecError, match=r"velocity has 3 entries, expected 6 \[v_fl, v_fr, v_rear, 0, 0, 0\]"):
        codec.decode_chassis_feedback(codec.encode_joint_state([0.0] * 3, [0.0] * 3, [], 0.0))
    with pytest.raises(codec.CodecError, match="p_des has 5 entries, expected 6 or 7"):
        codec.decode_motor_command(codec.encode_motor_command(MotorCommand(*(np.zeros(5) for _ in range(5))), 0.0),
                                   joints=6, optional_extra=1)
    with pytest.raises(codec.CodecError, match=r"torso: position has 3 entries, expected 4 \[J1..J4\]"):
        codec.decode_torso_feedback(codec.encode_joint_state([0.0] * 3, [0.0] * 4, [], 0.0), "torso")


def test_non_finite_values_are_refused():
    msg = codec.encode_joint_state([0.0, math.nan, 0.0, 0.0], [0.0] * 4, [], 0.0)
    with pytest.raises(codec.CodecError, match=r"position has non-finite entries at indices \[1\]"):
        codec.decode_torso_feedback(msg)
    bad = MotorCommand(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), np.array([0.0, math.inf, 0.0, 0.0]))
    with pytest.raises(codec.CodecError, match=r"MotorCommand.t_ff holds non-finite values"):
        codec.encode_motor_command(bad, 0.0)
    with pytest.raises(codec.CodecError, match=r"gripper stroke: nan mm is outside \[0, 100\] mm"):
        codec.decode_stroke(Float32(data=math.nan))
    with pytest.raises(codec.CodecError, match=r"150.0 mm is outside"):
        codec.encode_stroke(150.0)


def test_the_header_stamp_is_read_from_serialized_bytes():
    from rclpy.serialization import serialize_message

    command = MotorCommand(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6))
    msg = codec.encode_motor_command(command, 1234.5678, name="left_arm")
    assert codec.raw_header_stamp(serialize_message(msg)) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
    with pytest.raises(codec.CodecError, match="not a CDR message"):
        codec.raw_header_stamp(b"\x07\x01\x00\x00")


# --- the hot path's own serialization, against rclpy's -----------------------------------------------------

finite_values = st.lists(st.floats(-1e6, 1e6, allow_nan=False), max_size=9)
names = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=12)  # ROS strings: no NUL inside


@settings(max_examples=200)
@given(finite_values, finite_values, finite_values, st.lists(names, max_size=4), names,
       st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))
def test_parse_joint_state_reads_what_rclpy_serializes(position, velocity, effort, names, frame, sec, nanosec):
    msg = JointState(name=names, position=position, velocity=velocity, effort=effort)
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, sec, nanosec
    fields = codec.parse_joint_state(serialize_message(msg))
    assert fields.stamp == pytest.approx(sec + 1e-9 * nanosec, abs=1e-9)
    for key in ("position", "velocity", "effort"):
        np.testing.assert_array_equal(getattr(fields, key), np.asarray(getattr(msg, key), float))


@settings(max_examples=200)
@given(st.integers(1, 8).flatmap(lambda n: st.tuples(*(st.lists(st.floats(-1e4, 1e4, width=32), min_size=n,
                                                                  max_size=n) for _ in range(5)))),
       names, st.floats(0.0, 2e9), st.integers(0, 255))
def test_serialize_motor_command_writes_what_rclpy_serializes(arrays, name, stamp, mode):
    command = MotorCommand(*(np.array(a) for a in arrays), mode=mode)
    ours = codec.serialize_motor_command(command, stamp, name)
    theirs = serialize_message(codec.encode_motor_command(command, stamp, name))
    assert len(ours) == len(theirs)  # the same layout (rclpy leaves its padding bytes uninitialised)
    decoded, expected = deserialize_message(ours, MotorControl), deserialize_message(theirs, MotorControl)
    assert decoded.header == expected.header and decoded.name == name and decoded.mode == mode
    for key in codec.MOTOR_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(decoded, key)), np.asarray(getattr(expected, key)))


def test_serialize_motor_command_refuses_non_finite_values():
    command = MotorCommand(np.zeros(3), np.zeros(3), np.ones(3), np.ones(3), np.array([0.0, math.nan, 0.0]))
    with pytest.raises(codec.CodecError, match=r"MotorCommand.t_ff holds non-finite values"):
        codec.serialize_motor_command(command, 1.0)


@settings(max_examples=100)
@given(st.integers(0, 6).flatmap(lambda n: st.tuples(st.lists(names, min_size=n, max_size=n),
                                                     *(st.lists(st.floats(allow_nan=False), min_size=n, max_size=n)
                                                       for _ in range(3)))),
       st.floats(0.0, 2e9))
def test_joint_state_writer_writes_what_rclpy_reads(arrays, stamp):
    joint_names, position, velocity, effort = arrays
    ours = codec.JointStateWriter(joint_names).serialize(stamp, position, velocity, effort)
    expected = JointState(name=joint_names, position=position, velocity=velocity, effort=effort)
    expected.header.stamp = codec.seconds_to_stamp(stamp)
    assert deserialize_message(ours, JointState) == expected
    assert codec.parse_joint_state(ours).stamp == pytest.approx(codec.stamp_to_seconds(expected.header.stamp))


@settings(max_examples=100)
@given(st.lists(st.tuples(names, names, st.tuples(*[st.floats(-1e3, 1e3)] * 3),
                          st.tuples(*[st.floats(-1.0, 1.0)] * 4)), max_size=5), st.floats(0.0, 2e9))
def test_transforms_writer_writes_what_rclpy_reads(frames, stamp):
    ours = codec.TransformsWriter([(parent, child) for parent, child, _, _ in frames]).serialize(
        stamp, [t for *_, t, _ in frames], [r for *_, r in frames])
    expected = TFMessage()
    for parent, child, (x, y, z), (qx, qy, qz, qw) in frames:
        transform = TransformStamped(child_frame_id=child)
        transform.header.frame_id, transform.header.stamp = parent, codec.seconds_to_stamp(stamp)
        transform.transform.translation.x, transform.transform.translation.y, transform.transform.translation.z = \
            x, y, z
        rotation = transform.transform.rotation
        rotation.x, rotation.y, rotation.z, rotation.w = qx, qy, qz, qw
        expected.transforms.append(transform)
    assert deserialize_message(ours, TFMessage) == expected


finite = st.floats(-1e3, 1e3)


@settings(max_examples=100)
@given(names, names, st.lists(finite, min_size=codec.ODOMETRY_VALUES, max_size=codec.ODOMETRY_VALUES),
       st.floats(0.0, 2e9))
def test_stamped_doubles_writer_writes_what_rclpy_reads(frame, child, values, stamp):
    """PoseStamped, TwistStamped and Odometry written as bytes, against the same messages built and serialized by
    rclpy: the same message read back (rclpy leaves its padding bytes uninitialised, so bytes do not compare)."""
    pose, twist = PoseStamped(), TwistStamped()
    odometry = Odometry(child_frame_id=child)
    for msg in (pose, twist, odometry):
        msg.header.frame_id, msg.header.stamp = frame, codec.seconds_to_stamp(stamp)
    p = pose.pose
    (p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z,
     p.orientation.w) = values[:7]
    t = twist.twist
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = values[7:13]
    odometry.pose.pose, odometry.pose.covariance = p, values[7:43]
    odometry.twist.twist, odometry.twist.covariance = t, values[43:79]
    laid_out = [*values[:7], *values[7:43], *values[7:13], *values[43:79]]
    cases = ((codec.StampedDoublesWriter(frame, codec.POSE_VALUES), values[:7], pose),
             (codec.StampedDoublesWriter(frame, codec.TWIST_VALUES), values[7:13], twist),
             (codec.StampedDoublesWriter(frame, codec.ODOMETRY_VALUES, child), laid_out, odometry))
    for writer, written, msg in cases:
        assert deserialize_message(writer.serialize(stamp, written), type(msg)) == msg


def test_pose_values_are_the_position_and_quaternion_of_a_pose():
    pose = np.eye(4)
    pose[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # 90° about z
    pose[:3, 3] = [0.1, -0.2, 0.3]
    assert codec.pose_values(pose) == pytest.approx([0.1, -0.2, 0.3, 0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)])


def test_the_writers_refuse_values_of_the_wrong_size():
    with pytest.raises(codec.CodecError, match="JointState: 2 values for 3 joints"):
        codec.JointStateWriter(["a", "b", "c"]).serialize(1.0, [0.0, 0.0], [0.0] * 3, [0.0] * 3)
    with pytest.raises(codec.CodecError, match="TFMessage: 1 translations and 2 rotations for 2 frames"):
        codec.TransformsWriter([("a", "b"), ("b", "c")]).serialize(1.0, [(0, 0, 0)], [(0, 0, 0, 1)] * 2)
    with pytest.raises(codec.CodecError, match="6 values for a message of 7"):
        codec.StampedDoublesWriter("odom", codec.POSE_VALUES).serialize(1.0, [0.0] * 6)
