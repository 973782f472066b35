"""The operator UI's parts without a browser: URDF visuals, the scene's poses, the base pad, status text, options."""

from __future__ import annotations

import math
import socket
import time
import xml.etree.ElementTree as ElementTree

import numpy as np
import pinocchio as pin
import pytest
import rclpy
import viser
import yaml
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from r1_wbc_msgs.msg import BatteryStatus, ChassisStatus, ControllerStatus, GroupStatus, LoopStatus
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from r1_wbc.control.state import ChassisFeedback, JointFeedback
from r1_wbc.robot.config import DEFAULT_CONFIG, load_config, merge
from r1_wbc.robot.model import DEFAULT_URDF, ModelError, RobotModel
from r1_wbc.ros import codec
from r1_wbc.ros.cli import main
from r1_wbc.ui.app import OperatorNode, UIOptions
from r1_wbc.ui.scene import RobotScene, read_visuals, rpy_to_wxyz, se3_to_wxyz_position, yaw_to_wxyz
from r1_wbc.ui.teleop import PadLimits, format_status, pad_twist, yaw_of

ROBOT = RobotModel()
URDF_HEAD = '<?xml version="1.0"?><robot name="t"><link name="a">'


def write_urdf(tmp_path, visuals: str):
    path = tmp_path / "t.urdf"
    path.write_text(f"{URDF_HEAD}{visuals}</link></robot>")
    return path


def test_every_visual_of_our_urdf_is_read_with_its_colour():
    visuals = read_visuals(DEFAULT_URDF)
    count = len(ElementTree.parse(DEFAULT_URDF).getroot().findall("link/visual"))
    assert len(visuals.visuals) == count > 30 and visuals.skipped == ()
    assert all(ROBOT.model.existFrame(v.link) for v in visuals.visuals)
    gripper = [v for v in visuals.visuals if v.link == "left_gripper_link"]
    assert len(gripper) == 1 and gripper[0].shape == "cylinder" and gripper[0].rgb == (242, 140, 26)
    (base,) = [v for v in visuals.visuals if v.link == "base_link"]
    assert base.shape == "box" and base.size == (0.675, 0.636, 0.18) and base.position == (-0.033, 0.0, 0.211)


def test_meshes_are_skipped_and_bad_geometry_named(tmp_path):
    mesh = '<visual><geometry><mesh filename="package://r1/base.stl"/></geometry></visual>'
    sphere = '<visual><origin xyz="0 0 1"/><geometry><sphere radius="0.1"/></geometry></visual>'
    visuals = read_visuals(write_urdf(tmp_path, mesh + sphere))
    assert visuals.skipped == ("a: mesh",)
    assert [(v.shape, v.size, v.position) for v in visuals.visuals] == [("sphere", (0.1,), (0.0, 0.0, 1.0))]
    bad_origin = '<visual><origin xyz="0 0"/><geometry><sphere radius="0.1"/></geometry></visual>'
    with pytest.raises(ModelError, match=r"link 'a' visual origin xyz: needs 3 finite numbers"):
        read_visuals(write_urdf(tmp_path, bad_origin))
    with pytest.raises(ModelError, match="dimensions must be positive"):
        read_visuals(write_urdf(tmp_path, '<visual><geometry><box size="1 0 1"/></geometry></visual>'))
    with pytest.raises(ModelError, match="cannot read the URDF"):
        read_visuals(tmp_path / "missing.urdf")


def test_rotations_convert_to_viser_quaternions():
    assert np.allclose(rpy_to_wxyz((0.0, 0.0, math.pi / 2)), (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))
    assert np.allclose(rpy_to_wxyz((math.pi / 2, 0.0, 0.0)), (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0))
    for yaw in (-3.0, -0.5, 0.0, 1.2, 3.1):
        assert yaw_of(yaw_to_wxyz(yaw)) == pytest.approx(yaw)


def test_scene_poses_every_link_by_forward_kinematics():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = RobotScene(server, ROBOT, read_visuals(DEFAULT_URDF))
        config = load_config()
        q = ROBOT.configuration({g: np.asarray(v) for g, v in config.ready_pose.items()})
        scene.update(q, (1.0, -2.0), 0.7)
        assert np.allclose(scene.base.position, (1.0, -2.0, 0.0))
        assert yaw_of(scene.base.wxyz) == pytest.approx(0.7, abs=1e-3)
        for link in ("torso_link4", "left_gripper_link", "right_arm_link3", "wheel_motor_link1"):
            wxyz, position = se3_to_wxyz_position(ROBOT.frame_pose(q, link))
            frame = scene.link_frames[link]
            assert np.allclose(frame.position, position) and np.allclose(frame.wxyz, wxyz), link
            assert np.allclose(position, ROBOT.frame_pose(q, link).translation, atol=1e-4), link
        assert np.linalg.norm(scene.link_frames["left_gripper_link"].position) > 0.3  # not the neutral pose
    finally:
        server.stop()


def test_pad_twist_is_zero_at_rest_proportional_and_capped():
    pad = PadLimits(max_linear_m_s=0.4, max_angular_rad_s=0.8, reach_m=0.2, dead_zone=0.1)
    assert pad_twist((0.0, 0.0), 0.0, pad) == (0.0, 0.0, 0.0)
    assert pad_twist((0.015, -0.01), 0.1, pad) == (0.0, 0.0, 0.0)  # inside the dead zone
    vx, vy, wz = pad_twist((0.2, 0.0), -math.pi / 2, pad)
    assert (vx, vy, wz) == pytest.approx((0.4, 0.0, -0.8))
    vx, vy, _ = pad_twist((0.0, 0.11), 0.0, pad)
    assert vx == 0.0 and vy == pytest.approx(0.4 * (0.55 - 0.1) / 0.9)
    vx, vy, _ = pad_twist((1.0, 1.0), 0.0, pad)  # far beyond the reach: the speed is capped as a vector
    assert math.hypot(vx, vy) == pytest.approx(0.4) and vx == pytest.approx(vy)
    with pytest.raises(ValueError, match="finite"):
        pad_twist((math.nan, 0.0), 0.0, pad)
    with pytest.raises(ValueError, match="max_linear_m_s must be a positive finite number"):
        PadLimits(max_linear_m_s=0.0)
    with pytest.raises(ValueError, match="dead_zone"):
        PadLimits(dead_zone=1.0)


def arm_status(name: str, mode: str, target: np.ndarray | None = None, position_error_m: float = 0.0,
               limited_by: str = "") -> GroupStatus:
    """An arm's status in ``mode``, with a hand target at ``target`` (m, base_link) if given."""
    group = GroupStatus(name=name, mode=mode, safety_state="ok", has_target=target is not None,
                        target_position_error=position_error_m, limited_by=limited_by)
    if target is not None:
        group.target.position.x, group.target.position.y, group.target.position.z = (float(v) for v in target)
    return group


def test_the_status_panel_summarises_the_typed_status():
    status = ControllerStatus(
        commanding=True, loop=LoopStatus(rate_hz=499.4, target_rate_hz=500.0, late_share=0.002),
        groups=[GroupStatus(name="torso", mode="hold", safety_state="ok"),
                arm_status("left_arm", "ik", np.array([0.35, 0.2, 0.8]), 0.0012, "joint limit left_arm_joint4"),
                GroupStatus(name="right_arm", mode="hold", safety_state="damped_hold",
                            safety_reason="feedback lost: right_arm")],
        rejected_count=3, rejected=["old one", "left target: frame_id 'map' is not base_link"],
        guard_checked=1000, guard_corrected=2, guard_reports=["torso velocity clamped"],
        battery=BatteryStatus(level="ok", voltage=51.2, current=3.4, charge=76.0, age=0.2),
        chassis=ChassisStatus(remote_mode=5, driven_by="host"))
    text = format_status(status, 0.3)
    for piece in ("status 0.3 s old", "loop 499.4 Hz of 500, 0.2% of ticks late", "e-stop released",
                  "battery 76.0 %, 51.2 V, 3.4 A\n", "remote: mode 5 (host); base driven by host",
                  "- torso: hold, ok", "- left_arm: ik, ok; target error 1.2 mm",
                  "**limited by joint limit left_arm_joint4**", "- right_arm: hold, **damped_hold** (feedback lost: "
                  "right_arm)", "rejected: 3 since start, latest `left target: frame_id 'map' is not base_link`",
                  "output guard: 2 of 1000 commands corrected, latest `torso velocity clamped`"):
        assert piece in text, piece
    assert "stale" not in text and "old one" not in text and "not commanding" not in text
    status.estop, status.loop.late_share, status.commanding, status.missing = "e-stop by the UI", 0.2, False, ["torso"]
    status.rejected, status.guard_reports = [], []
    status.battery = BatteryStatus(level="critical", critical=True, voltage=44.0, current=2.0, charge=8.0,
                                   reason="battery critical: 8.0 %")
    status.chassis = ChassisStatus(remote_mode=2, driven_by="remote sticks")
    text = format_status(status, 5.0)
    for piece in ("battery 8.0 %, 44.0 V, 2.0 A, **critical**: battery critical: 8.0 %",
                  "remote: mode 2 (remote controller); base driven by remote sticks",
                  "(**stale**: is the controller running?)", "**e-stop: e-stop by the UI**", "**20.0% of ticks late**",
                  "**not commanding**: no feedback yet from torso", "no rejected command",
                  "output guard: 2 of 1000 commands corrected\n"):
        assert piece in text + "\n", piece
    assert "no status" in format_status(None, 0.0)


def test_options_are_checked(tmp_path, capsys):
    for argv in (["ui", "--port", "70000"], ["ui", "--rate", "0"], ["ui", "--max-linear-speed", "-1"]):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
    assert "outside" in capsys.readouterr().err
    config = tmp_path / "slow.yaml"
    config.write_text(yaml.safe_dump(merge(yaml.safe_load(DEFAULT_CONFIG.read_text()),
                                           {"chassis": {"max_linear_speed": 0.2}})))
    assert main(["ui", "--config", str(config), "--max-linear-speed", "0.3"]) == 2
    assert "--max-linear-speed 0.3 exceeds chassis.max_linear_speed = 0.2" in capsys.readouterr().err


def test_a_taken_port_or_a_foreign_host_is_refused(ros_context):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(OSError, match=f"port {port} on 127.0.0.1 is in use"):
            OperatorNode(ROBOT, load_config(), UIOptions(port=port), context=ros_context)
    with pytest.raises(OSError, match="port 0 on 192.0.2.1 cannot be served"):  # not an address of this machine
        OperatorNode(ROBOT, load_config(), UIOptions(host="192.0.2.1", port=0), context=ros_context)


def test_the_node_draws_what_the_driver_and_controller_publish(ros_context):
    """Feedback, odometry, a measured hand pose and a status, published over ROS, pose the scene."""
    config = load_config()
    node = OperatorNode(ROBOT, config, UIOptions(port=0), context=ros_context)
    feeder = rclpy.create_node("feeder", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(feeder)
    ready = {g: np.asarray(v) for g, v in config.ready_pose.items()}
    steering = np.array([0.3, -0.2, 0.1])
    zeros = np.zeros(6)
    messages = {
        "/hdas/feedback_arm_left": codec.encode_arm_feedback(JointFeedback(ready["left_arm"], zeros, zeros, 1.0), 0.0),
        "/hdas/feedback_arm_right": codec.encode_arm_feedback(JointFeedback(ready["right_arm"], zeros, zeros, 1.0),
                                                              0.0),
        "/hdas/feedback_torso": codec.encode_torso_feedback(JointFeedback(ready["torso"], zeros[:4], zeros[:4], 1.0)),
        "/hdas/feedback_chassis": codec.encode_chassis_feedback(ChassisFeedback(steering, zeros[:3], 1.0)),
        "/hdas/feedback_gripper_left": codec.encode_gripper_feedback(60.0, 1.0),
        "/hdas/feedback_gripper_right": codec.encode_gripper_feedback(20.0, 1.0),
    }
    publishers = {topic: feeder.create_publisher(JointState, topic, 10) for topic in messages}
    odom = Odometry()
    odom.pose.pose.position.x, odom.pose.pose.position.y = 0.5, -0.25
    odom.pose.pose.orientation.w, odom.pose.pose.orientation.z = math.cos(0.15), math.sin(0.15)
    odom_pub = feeder.create_publisher(Odometry, "/odom", 10)
    q = ROBOT.configuration({**ready, "steering": steering, "left_gripper": np.array([0.03, 0.03]),
                             "right_gripper": np.array([0.01, 0.01])})
    hand_in_torso = ROBOT.frame_pose(q, "left_gripper_link", "torso_link4")
    hand_msg = PoseStamped()
    hand_msg.pose.position.x, hand_msg.pose.position.y, hand_msg.pose.position.z = hand_in_torso.translation
    x, y, z, w = pin.Quaternion(hand_in_torso.rotation).coeffs()
    hand_msg.pose.orientation.x, hand_msg.pose.orientation.y, hand_msg.pose.orientation.z = x, y, z
    hand_msg.pose.orientation.w = w
    hand_pub = feeder.create_publisher(PoseStamped, "/motion_control/pose_ee_arm_left", 10)
    target = np.array([0.35, 0.2, 0.8])
    status = ControllerStatus(commanding=True, groups=[arm_status("left_arm", "ik", target, 0.0034),
                                                       arm_status("right_arm", "hold")])
    status_pub = feeder.create_publisher(ControllerStatus, "/r1_wbc/status", 10)
    try:
        deadline = time.monotonic() + 20.0
        drawn = False
        while time.monotonic() < deadline and not drawn:
            for topic, msg in messages.items():
                publishers[topic].publish(msg)
            odom_pub.publish(odom)
            hand_pub.publish(hand_msg)
            status_pub.publish(status)
            executor.spin_once(timeout_sec=0.02)
            drawn = node.commanded["left"].visible and node.measured["left"].visible and bool(
                np.linalg.norm(node.robot_scene.base.position[:2] - (0.5, -0.25)) < 1e-3) \
                and "ik" in node.mode_text["left"].content
        assert drawn, "the scene was not posed from the published messages in 20 s"
        for link in ("left_gripper_link", "right_gripper_finger_link1", "steer_motor_link2", "torso_link3"):
            assert np.allclose(node.robot_scene.link_frames[link].position, ROBOT.frame_pose(q, link).translation,
                               atol=2e-4), link
        assert yaw_of(node.robot_scene.base.wxyz) == pytest.approx(0.3, abs=1e-3)
        hand = ROBOT.frame_pose(q, "left_gripper_link")
        assert np.allclose(node.measured["left"].position, hand.translation, atol=2e-4)
        assert np.allclose(node.gizmos["left"].position, hand.translation, atol=2e-4)  # rests on the hand
        assert np.allclose(node.commanded["left"].position, target) and not node.commanded["right"].visible
        assert node.mode_text["left"].content == "mode: **ik**, target error 3.4 mm"
        assert node.mode_text["right"].content == "mode: **hold**"
        assert "- left_arm: ik, ok; target error 3.4 mm" in node.status_text.content
    finally:
        node.stop()
        executor.shutdown()
        node.destroy_node()
        feeder.destroy_node()
