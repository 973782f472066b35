"""The vendor's clients over real ROS 2 against the simulated R1: the publishing patterns public R1 code uses (QoS,
rates, message types, frames, stamps) all move the robot, and two controllers on one robot do not alternate.

The clients here publish the way other people's code does: best-effort depth-1 or reliable transient-local
publishers made with plain rclpy, TwistStamped and JointState messages built field by field, empty frames and
zero velocities, at the rates public clients use (joint targets at 30 Hz, pose chunks at 15 Hz).
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from harness import Stack, stamp_seconds
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GRIPPER_FRAMES, MOTOR_GROUPS, TORSO_FRAME

CONFIG = load_config()
READY = {group: np.array(CONFIG.ready_pose[group]) for group in MOTOR_GROUPS}
BEST_EFFORT = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
TRANSIENT_LOCAL = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
JOINT_TOPICS = {"torso": "/motion_target/target_joint_state_torso",
                "left_arm": "/motion_target/target_joint_state_arm_left",
                "right_arm": "/motion_target/target_joint_state_arm_right"}
REACHED = 5e-3  # rad, m


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("clients")) as stack:
        stack.wait_for_commands()
        yield stack


class Client:
    """Another program's publisher: plain rclpy, its own QoS."""

    def __init__(self, stack: Stack, msg_type, topic: str, qos: QoSProfile) -> None:
        self.stack = stack
        self.publisher = stack.node.create_publisher(msg_type, topic, qos)
        stack.wait_until(lambda: self.publisher.get_subscription_count() > 0, 10.0, f"the controller on {topic}")
        # The writer has matched the controller's reader; the reader matches the writer on its own discovery, and
        # a best-effort reader drops what an unmatched writer sends (a one-shot target lost, seen under load).
        # The harness's publishers give discovery the same half second (Stack.publish).
        time.sleep(0.5)

    def send(self, msg) -> None:
        self.publisher.publish(msg)

    def close(self) -> None:
        self.stack.node.destroy_publisher(self.publisher)


def joints_msg(positions, velocity=None, stamp: float = 0.0) -> JointState:
    msg = JointState(position=[float(x) for x in positions])
    if velocity is not None:
        msg.velocity = [float(x) for x in velocity]
    if stamp:
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int((stamp % 1.0) * 1e9)
    return msg


def holding(stack: Stack) -> bool:
    return all(mode == "hold" for mode in stack.modes().values())


def go_ready(stack: Stack) -> None:
    for group in MOTOR_GROUPS:
        stack.publish(JointState, JOINT_TOPICS[group], joints_msg(READY[group]))
    stack.wait_until(lambda: all(np.abs(stack.positions(g) - READY[g]).max() < REACHED for g in MOTOR_GROUPS)
                     and holding(stack), 30.0, "the ready pose")


def stream_until(stack: Stack, client: Client, make, rate_hz: float, reached, timeout: float, what: str) -> None:
    """Publish ``make(t)`` at ``rate_hz`` (t: seconds since the start) until ``reached()``, then wait for the
    controller to end the stream (it brakes a stream silent for ``safety.stream_timeout``) and hold."""
    start = time.monotonic()
    while not reached():
        elapsed = time.monotonic() - start
        assert elapsed < timeout, f"timed out after {timeout} s waiting for {what}"
        client.send(make(elapsed))
        time.sleep(1.0 / rate_hz)
    # A target sent within stream_timeout of the stream's last would continue the stream (and be braked with it).
    time.sleep(CONFIG.safety.stream_timeout + 0.2)
    stack.wait_until(lambda: holding(stack), 10.0, "the stream's end")


def test_a_best_effort_joint_stream_at_30_hz_moves_the_arm(stack):
    go_ready(stack)
    client = Client(stack, JointState, JOINT_TOPICS["left_arm"], BEST_EFFORT)
    goal = READY["left_arm"] + np.array([0.4, -0.3, 0.3, 0.4, 0.3, 0.4])
    try:
        # A teleoperation client: each message a step toward the goal (at most 0.4 rad, as public clients send).
        stream_until(stack, client, lambda t: joints_msg(READY["left_arm"] + (goal - READY["left_arm"]) *
                                                          min(t / 1.5, 1.0)), 30.0,
                     lambda: np.abs(stack.positions("left_arm") - goal).max() < REACHED, 20.0, "the streamed goal")
    finally:
        client.close()


def test_zero_and_empty_velocities_mean_the_configured_caps(stack):
    """Some clients fill ``velocity`` with zeros, others leave it empty: both move at the configured caps (zeros
    are not a speed cap of 0), and the status says how the zeros were read."""
    go_ready(stack)
    for velocity, offset, note in ((np.zeros(6), 0.3, "configured speed caps"), (None, -0.3, "")):
        goal = READY["right_arm"] + offset * np.array([1.0, -0.5, 0.5, 1.0, 0.5, 1.0])
        stack.publish(JointState, JOINT_TOPICS["right_arm"], joints_msg(goal, velocity))
        stack.wait_until(lambda g=goal: np.abs(stack.positions("right_arm") - g).max() < REACHED and holding(stack),
                         20.0, f"the goal with velocity {velocity}")
        assert note in stack.group("right_arm").command_note and bool(note) == bool(stack.group("right_arm")
                                                                                     .command_note)


def test_a_transient_local_one_shot_target_moves_the_torso(stack):
    go_ready(stack)
    goal = READY["torso"] + np.array([0.1, -0.1, 0.05, 0.2])
    client = Client(stack, JointState, JOINT_TOPICS["torso"], TRANSIENT_LOCAL)
    try:
        client.send(joints_msg(goal))
        stack.wait_until(lambda: np.abs(stack.positions("torso") - goal).max() < REACHED, 20.0, "the torso goal")
    finally:
        client.close()


def test_best_effort_pose_chunks_at_15_hz_with_an_empty_frame_reach_the_hand(stack):
    """An action-chunk policy: the gripper_link pose relative to torso_link4, empty frame_id, 15 Hz."""
    go_ready(stack)
    q = stack.configuration()
    start = stack.robot.frame_pose(q, GRIPPER_FRAMES["left_arm"], TORSO_FRAME).homogeneous
    goal = start.copy()
    goal[:3, 3] += [0.06, 0.04, 0.05]
    client = Client(stack, PoseStamped, "/motion_target/target_pose_arm_left", BEST_EFFORT)

    def chunk(t: float) -> PoseStamped:
        msg = PoseStamped()  # frame_id "" and a zero stamp, as such clients send
        position = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * min(t / 1.0, 1.0)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
        quaternion = pin.Quaternion(goal[:3, :3])
        msg.pose.orientation.x, msg.pose.orientation.y = quaternion.x, quaternion.y
        msg.pose.orientation.z, msg.pose.orientation.w = quaternion.z, quaternion.w
        return msg

    def in_torso() -> np.ndarray:
        return stack.robot.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"], TORSO_FRAME).homogeneous

    try:
        stream_until(stack, client, chunk, 15.0, lambda: np.linalg.norm(in_torso()[:3, 3] - goal[:3, 3]) < 3e-3,
                     20.0, "the hand at the chunked goal")
    finally:
        client.close()


def test_a_target_in_torso_link4_stays_there_while_the_torso_moves(stack):
    """The vendor's frame: the hand keeps its pose relative to torso_link4 while a torso joint target moves the
    torso (a target fixed in base_link at its arrival, as before, ends 10+ cm off in the torso frame)."""
    go_ready(stack)
    q = stack.configuration()
    target = stack.robot.frame_pose(q, GRIPPER_FRAMES["left_arm"], TORSO_FRAME).homogeneous
    target[:3, 3] += [0.05, 0.0, 0.03]
    msg = PoseStamped()
    msg.header.frame_id = "torso_link4"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in target[:3, 3])
    quaternion = pin.Quaternion(target[:3, :3])
    msg.pose.orientation.x, msg.pose.orientation.y = quaternion.x, quaternion.y
    msg.pose.orientation.z, msg.pose.orientation.w = quaternion.z, quaternion.w
    stack.publish(PoseStamped, "/motion_target/target_pose_arm_left", msg)
    time.sleep(0.5)
    torso_goal = READY["torso"] + np.array([0.15, -0.15, 0.0, 0.3])
    stack.publish(JointState, JOINT_TOPICS["torso"], joints_msg(torso_goal))

    def error() -> float:
        pose = stack.robot.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"], TORSO_FRAME).homogeneous
        return float(np.linalg.norm(pose[:3, 3] - target[:3, 3]))

    stack.wait_until(lambda: np.abs(stack.positions("torso") - torso_goal).max() < REACHED and error() < 3e-3,
                     30.0, "the torso at its goal and the hand at its target in torso_link4")
    assert stack.group("left_arm").target_frame == "torso_link4"


def test_jointstate_gripper_strokes_and_twiststamped_base_twists(stack):
    gripper = Client(stack, JointState, "/motion_target/target_position_gripper_left", BEST_EFFORT)
    base = Client(stack, TwistStamped, "/motion_target/target_speed_chassis", BEST_EFFORT)
    strokes = []
    stack.node.create_subscription(JointState, "/hdas/feedback_gripper_left", lambda m: strokes.append(m.position[0]),
                                   10)
    try:
        stream_until(stack, gripper, lambda t: JointState(position=[70.0]), 10.0,
                     lambda: bool(strokes) and abs(strokes[-1] - 70.0) < 1.0, 10.0, "the gripper at 70 mm")

        def twist(t: float) -> TwistStamped:
            msg = TwistStamped()
            msg.header.frame_id = "base_link"
            msg.twist.linear.x = 0.2
            return msg

        moved = []
        stack.node.create_subscription(PoseStamped, "/sim/base_pose", lambda m: moved.append(m.pose.position.x), 10)
        stack.wait_until(lambda: bool(moved), 5.0, "the true base pose")
        start = moved[-1]
        stream_until(stack, base, twist, 20.0, lambda: moved[-1] - start > 0.1, 10.0, "the base 10 cm forward")
    finally:
        gripper.close()
        base.close()


def test_two_controllers_on_one_robot_do_not_alternate(stack):
    """A second r1_wbc started on the same robot sees the first one's publishers and yields; the first never
    notices it. For 30 s: exactly one publisher on each motor topic, the second controller yielded throughout,
    the first never yielded (its log names every change of safety state) and the arms' commands from it alone.
    (The first's commands are not checked for gaps: a stall of this shared machine stopped them for 0.34 s once,
    with no second publisher and no change of state.)"""
    log_start = len(stack.log("controller"))
    stack.start_process("controller2", "run", "--config", str(stack.config_path))
    first_id = stack.controller_status.controller_id
    since = time.time()

    def second():
        return next((s for s in stack.statuses.values() if s.controller_id != first_id), None)

    try:  # (the module's stack is shared: a failure here must not leave the second controller running)
        stack.wait_until(lambda: second() is not None, 60.0, "the second controller's status")
        end = time.monotonic() + 30.0
        while time.monotonic() < end:
            for key in ("control_arm_left", "control_arm_right", "control_torso"):
                publishers = stack.node.get_publishers_info_by_topic(f"/motion_control/{key}")
                assert len(publishers) == 1, f"/motion_control/{key}: {len(publishers)} publishers"
            status = second()
            if status.commanding:
                assert all(g.safety_state == "yielded" for g in status.groups if g.name in MOTOR_GROUPS), \
                    status.groups
            time.sleep(0.5)
    finally:
        stack.stop_process("controller2")
    for group in MOTOR_GROUPS:
        with stack.lock:
            stamps = np.array([stamp_seconds(m) for _t, m in stack.commands[group] if stamp_seconds(m) > since])
        gaps = np.diff(stamps)
        assert stamps.size > 25 * CONFIG.control_rate_hz, f"{group}: {stamps.size} commands in 30 s"
        assert np.all(gaps > 0.0), f"{group}: commands from two controllers interleaved"
    changes = [line for line in stack.log("controller")[log_start:].splitlines() if "yielded" in line]
    assert not changes, f"the first controller yielded: {changes}"

