"""MCAP recordings: schemas in the rosbag2 layout, messages that an independent decoder (mcap_ros2) reads back."""

from __future__ import annotations

import pytest
from hdas_msg.msg import MotorControl
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

from r1_wbc.records.recording import SEPARATOR, McapWriter, RecordingError, census, message_schema, nested_types


def test_nested_types_of_a_definition():
    text = "# comment\nstd_msgs/Header header\nfloat64[] p_des\nHeader h2\nPoint p # same package\nint32 X=3\n"
    assert nested_types(text, "geometry_msgs") == ["std_msgs/Header", "geometry_msgs/Point"]


def test_schema_lists_every_nested_definition_once():
    schema = message_schema("nav_msgs/msg/Odometry")
    names = [line.removeprefix("MSG: ") for line in schema.splitlines() if line.startswith("MSG: ")]
    assert names[:2] == ["std_msgs/Header", "geometry_msgs/PoseWithCovariance"]
    assert len(names) == len(set(names))
    assert {"builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist", "geometry_msgs/Vector3"} <= set(names)
    assert schema.count(SEPARATOR) == len(names)


def test_an_unknown_type_is_a_clear_error():
    with pytest.raises(RecordingError, match="no definition of nosuch_msgs/msg/Thing"):
        message_schema("nosuch_msgs/msg/Thing")


def test_recorded_messages_decode_with_an_independent_reader(tmp_path):
    path = tmp_path / "r.mcap"
    writer = McapWriter(path)
    writer.add_topic("/motion_control/control_torso", "hdas_msg/msg/MotorControl")
    writer.add_topic("/odom", "nav_msgs/msg/Odometry")
    for i in range(11):
        command = MotorControl(name="torso", p_des=[0.1 * i, 0.2, 0.3, 0.4], kp=[800.0] * 4, t_ff=[1.0, -2.0, 3, 4])
        command.header.stamp.sec = i
        writer.write("/motion_control/control_torso", serialize_message(command), 1_000_000_000 + i * 5_000_000)
    odom = Odometry(child_frame_id="base_link")
    odom.twist.twist.linear.x = 0.25
    writer.write("/odom", serialize_message(odom), 1_000_000_000)
    writer.close()

    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(channel.topic, schema.name, msg) for schema, channel, _m, msg in reader.iter_decoded_messages()]
    torso = [msg for topic, _s, msg in decoded if topic == "/motion_control/control_torso"]
    assert len(torso) == 11
    assert list(torso[3].p_des) == pytest.approx([0.3, 0.2, 0.3, 0.4]) and torso[3].header.stamp.sec == 3
    assert list(torso[0].t_ff) == [1.0, -2.0, 3.0, 4.0] and torso[0].name == "torso"
    (odom_back,) = [msg for topic, _s, msg in decoded if topic == "/odom"]
    assert odom_back.twist.twist.linear.x == 0.25 and odom_back.child_frame_id == "base_link"
    assert {name for _t, name, _m in decoded} == {"hdas_msg/msg/MotorControl", "nav_msgs/msg/Odometry"}

    topics = census(path)
    assert topics["/motion_control/control_torso"].messages == 11
    assert topics["/motion_control/control_torso"].rate_hz == pytest.approx(200.0)
    assert topics["/odom"].messages == 1 and topics["/odom"].type_name == "nav_msgs/msg/Odometry"


def test_a_damaged_recording_is_a_clear_error(tmp_path):
    path = tmp_path / "bad.mcap"
    path.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="bad.mcap: not a readable MCAP file"):
        census(path)
