"""Cartesian and joint motion over real ROS 2 against the simulated R1 (separate processes).

Hand targets go to the vendor's topics; what is checked is the simulated robot's own motion, read back from the
driver's feedback. Every trial starts from the ready pose (a joint move), so that trials are independent.
Over the whole module, every motor command the controller published is checked for finiteness, joint, torque
and velocity limits, and continuity.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped
from harness import CLOCK_JITTER, COMMANDS, Stack, assert_commands_within_limits, stamp_seconds
from ruckig import InputParameter, Ruckig, Trajectory
from sensor_msgs.msg import JointState

from r1_wbc.control.dynamics import RigidBodyDynamics
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, REPO_ROOT, RobotModel

CONFIG = load_config()
READY = {g: np.array(v) for g, v in CONFIG.ready_pose.items()}
DT = 1.0 / CONFIG.control_rate_hz
REACHED_M = 2e-3
REACHED_RAD = math.radians(1.0)


class Collisions:
    """Distances between the listed collision primitives (Pinocchio + coal, independent of the IK's placo)."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.geometry = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
        for a, b in json.loads((REPO_ROOT / "urdf" / "collisions.json").read_text()):
            self.geometry.addCollisionPair(pin.CollisionPair(self.geometry.getGeometryId(f"{a}_0"),
                                                             self.geometry.getGeometryId(f"{b}_0")))
        self.data = pin.GeometryData(self.geometry)
        self.model_data = robot.model.createData()

    def min_distance(self, q: np.ndarray) -> float:
        return self.closest(q)[0]

    def closest(self, q: np.ndarray) -> tuple[float, str]:
        """The smallest distance (m) between listed primitives at ``q``, and which pair it is."""
        pin.computeDistances(self.robot.model, self.model_data, self.geometry, self.data, q)
        distances = [result.min_distance for result in self.data.distanceResults]
        pair = self.geometry.collisionPairs[int(np.argmin(distances))]
        names = (self.geometry.geometryObjects[pair.first].name, self.geometry.geometryObjects[pair.second].name)
        return min(distances), "/".join(names)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("motion")) as stack:
        stack.wait_for_commands()
        yield stack
        assert_commands_within_limits(stack, CONFIG)
        assert_commands_continuous_and_inside_joint_limits(stack)


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture(scope="module")
def collisions(robot):
    return Collisions(robot)


def assert_commands_continuous_and_inside_joint_limits(stack: Stack) -> None:
    for group in COMMANDS:
        limits = CONFIG.group(group)
        with stack.lock:
            messages = list(stack.commands[group])
        p_des = np.array([list(msg.p_des) for _t, msg in messages])
        below = np.array(limits.position_lower) - p_des.min(axis=0)
        above = p_des.max(axis=0) - np.array(limits.position_upper)
        assert np.all(below <= 1e-5), f"{group}: p_des below the lower limits by {below} rad"
        assert np.all(above <= 1e-5), f"{group}: p_des above the upper limits by {above} rad"
        steps = np.abs(np.diff(p_des, axis=0))
        # Each tick advances by its real period, which the stamps (taken at each tick's start) give; messages the
        # observer missed (a stalled test process) show as longer gaps.
        stamps = np.array([stamp_seconds(msg) for _t, msg in messages])
        allowed = (np.diff(stamps)[:, None] + CLOCK_JITTER) * np.array(limits.velocity) * 1.05 + 1e-6
        ratio = (steps / allowed).max(axis=1)
        worst = int(np.argmax(ratio))
        assert ratio[worst] <= 1.0, (f"{group}: |Δp_des| reached {ratio[worst]:.2f} × v_max·Δt between messages "
                                     f"{worst} and {worst + 1}: {p_des[worst]} -> {p_des[worst + 1]}")


def pose_msg(pose: np.ndarray, frame: str = "base_link", stamp: float | None = None,
             position_only: bool = False) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    if stamp is not None:
        msg.header.stamp.sec = int(stamp)
        msg.header.stamp.nanosec = int((stamp - int(stamp)) * 1e9)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in pose[:3, 3])
    if position_only:  # the all-zero quaternion: orientation free
        msg.pose.orientation.w = 0.0
        return msg
    quaternion = pin.Quaternion(pose[:3, :3])
    msg.pose.orientation.x, msg.pose.orientation.y = quaternion.x, quaternion.y
    msg.pose.orientation.z, msg.pose.orientation.w = quaternion.z, quaternion.w
    return msg


def send_pose(stack: Stack, arm: str, pose: np.ndarray, frame: str = "base_link", position_only: bool = False) -> None:
    stack.publish(PoseStamped, f"/motion_target/target_pose_arm_{arm.split('_')[0]}",
                  pose_msg(pose, frame, position_only=position_only))


def send_joints(stack: Stack, group: str, positions, velocities=(), names=()) -> None:
    topic = ("/motion_target/target_joint_state_torso" if group == "torso"
             else f"/motion_target/target_joint_state_arm_{group.split('_')[0]}")
    msg = JointState(name=list(names), position=[float(x) for x in positions], velocity=[float(x) for x in velocities])
    stack.publish(JointState, topic, msg)


def hand_pose(stack: Stack, arm: str) -> np.ndarray:
    return stack.robot.frame_pose(stack.configuration(), GRIPPER_FRAMES[arm]).homogeneous


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), float(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3])))


def all_holding(stack: Stack) -> bool:
    return all(mode == "hold" for mode in stack.modes().values())


def go_ready(stack: Stack) -> None:
    for group in MOTOR_GROUPS:
        send_joints(stack, group, READY[group])
    stack.wait_until(lambda: all(np.abs(stack.positions(g) - READY[g]).max() < 5e-3 for g in MOTOR_GROUPS)
                     and all_holding(stack), 20.0, "the ready pose")


def smoothing_duration(start: np.ndarray, goal: np.ndarray) -> float:
    """Duration (s) of the jerk-limited approach the configured Cartesian limits allow, planned independently."""
    cartesian = CONFIG.cartesian
    otg = Ruckig(6, DT)
    inp = InputParameter(6)
    inp.current_position = [0.0] * 6
    inp.target_position = [*(goal[:3, 3] - start[:3, 3]), *pin.log3(start[:3, :3].T @ goal[:3, :3])]
    inp.max_velocity = [cartesian.linear_velocity] * 3 + [cartesian.angular_velocity] * 3
    inp.max_acceleration = [cartesian.linear_acceleration] * 3 + [cartesian.angular_acceleration] * 3
    inp.max_jerk = [cartesian.linear_jerk] * 3 + [cartesian.angular_jerk] * 3
    trajectory = Trajectory(6)
    otg.calculate(inp, trajectory)
    return float(trajectory.duration)


def reachable_targets(robot: RobotModel, collisions: Collisions, dynamics: RigidBodyDynamics, rng,
                      arms: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Hand poses of random arm configurations near the ready pose (the torso, and any arm not drawn, at ready):
    at least 4 cm from every collision pair and with static loads well inside the torque limits."""
    while True:
        pose = dict(READY)
        for arm in arms:
            limits = CONFIG.group(arm)
            lower, upper = np.array(limits.position_lower) + 0.05, np.array(limits.position_upper) - 0.05
            pose[arm] = np.clip(READY[arm] + rng.uniform(-0.8, 0.8, 6), lower, upper)
        q = robot.configuration(pose)
        load = np.abs(dynamics.gravity(q))
        if (collisions.min_distance(q) > 0.04 and load[robot.v_index["torso"]].max() < 50.0
                and all(np.all(load[robot.v_index[arm]] < 0.8 * np.array(CONFIG.group(arm).torque))
                        for arm in arms)):
            return {arm: robot.frame_pose(q, GRIPPER_FRAMES[arm]).homogeneous for arm in arms}


def reach(stack: Stack, targets: dict[str, np.ndarray], position_only: bool = False) -> None:
    """Send the targets, then check each hand arrives within 2 mm and 1° in the time the limits allow."""
    starts = {arm: hand_pose(stack, arm) for arm in targets}
    if position_only:
        for arm, target in targets.items():
            target[:3, :3] = starts[arm][:3, :3]  # for the planned duration and the error: position alone
    planned = {arm: smoothing_duration(starts[arm], target) for arm, target in targets.items()}
    sent = time.monotonic()
    for arm, target in targets.items():
        send_pose(stack, arm, target, position_only=position_only)
    arrived = {}
    deadline = sent + max(planned.values()) + 4.0
    while len(arrived) < len(targets) and time.monotonic() < deadline:
        for arm, target in targets.items():
            position, angle = pose_error(hand_pose(stack, arm), target)
            angle = 0.0 if position_only else angle
            if arm not in arrived and position < REACHED_M and angle < REACHED_RAD:
                arrived[arm] = time.monotonic() - sent
        time.sleep(0.02)
    stack.wait_until(lambda: all_holding(stack), 10.0, "the motion to settle")
    time.sleep(1.0)  # the motors settle on the last command
    for arm, target in targets.items():
        position, angle = pose_error(hand_pose(stack, arm), target)
        angle = 0.0 if position_only else angle
        assert position < REACHED_M and angle < REACHED_RAD, (
            f"{arm}: {position * 1e3:.2f} mm, {math.degrees(angle):.2f}° from its target; status "
            f"{stack.group(arm)}")
        assert arm in arrived, f"{arm} arrived only after {planned[arm] + 4.0:.1f} s"
        # Never faster than the Cartesian limits allow (the arrival test is at 2 mm, so a little early).
        assert arrived[arm] > 0.7 * planned[arm], (f"{arm} arrived in {arrived[arm]:.2f} s, limits allow "
                                                   f"{planned[arm]:.2f} s")


@pytest.mark.parametrize("arm", ["left_arm", "right_arm"])
def test_twenty_random_targets_per_arm(stack, robot, collisions, arm):
    dynamics = RigidBodyDynamics(robot, {g: CONFIG.group(g).array("torque") for g in MOTOR_GROUPS})
    rng = np.random.default_rng(11 if arm == "left_arm" else 12)
    for _ in range(20):
        go_ready(stack)
        reach(stack, reachable_targets(robot, collisions, dynamics, rng, (arm,)))


def test_ten_two_hand_targets(stack, robot, collisions):
    dynamics = RigidBodyDynamics(robot, {g: CONFIG.group(g).array("torque") for g in MOTOR_GROUPS})
    rng = np.random.default_rng(13)
    for _ in range(10):
        go_ready(stack)
        reach(stack, reachable_targets(robot, collisions, dynamics, rng, ("left_arm", "right_arm")))
        distance, pair = collisions.closest(stack.configuration())
        assert distance > 0.0, f"{pair} in contact ({distance * 1e3:.1f} mm)"


def test_a_low_target_is_reached_by_bending_the_torso(stack, robot):
    go_ready(stack)
    torso_start = stack.positions("torso").copy()
    shoulder = robot.frame_pose(robot.configuration(READY), "left_arm_link2").translation
    target = np.eye(4)
    target[:3, 3] = shoulder + [0.3, 0.0, -0.8]  # low, in front of the base: beyond the arm's reach alone
    reach(stack, {"left_arm": target}, position_only=True)
    moved = np.abs(stack.positions("torso") - torso_start).max()
    assert moved > 0.05, f"the torso moved only {moved:.3f} rad for a target beyond the arm's reach"


def test_a_target_through_the_torso_stops_at_the_margin(stack, robot, collisions):
    go_ready(stack)
    since = time.monotonic()
    inside_chest = np.eye(4)
    inside_chest[:3, 3] = robot.frame_pose(robot.configuration(READY), "torso_link4").translation + [0.0, 0.0, 0.15]
    inside_chest[:3, :3] = hand_pose(stack, "left_arm")[:3, :3]
    send_pose(stack, "left_arm", inside_chest)
    stack.wait_until(lambda: "self-collision" in stack.group("left_arm").limited_by,
                     20.0, "the status to say the hand stopped at the collision margin")
    time.sleep(1.0)
    # Every commanded configuration since the target kept the margin.
    commanded = [{g: np.array(msg.p_des) for g, msg in tick.items()} for tick in stack.ticks(since)]
    worst = min(collisions.min_distance(robot.configuration(c)) for c in commanded[::5])
    assert worst >= CONFIG.ik.collision_margin - 1e-3, f"commanded configurations came within {worst * 1e3:.1f} mm"
    # And the measured robot keeps clear too.
    distance, pair = collisions.closest(stack.configuration())
    assert distance > 0.0, f"{pair} at {distance * 1e3:.1f} mm; tracking {stack.group('left_arm')}"


def test_a_streamed_circle_is_tracked_with_bounded_lag(stack):
    go_ready(stack)
    centre = hand_pose(stack, "right_arm")
    centre[:3, 3] += [0.1, 0.0, 0.1]
    radius, period = 0.06, 4.0
    reach(stack, {"right_arm": _circle_point(centre, radius, 0.0, period)})
    errors = []
    start = last_send = time.monotonic()
    recovering_until = 1.0
    while (elapsed := time.monotonic() - start) < 2 * period:
        target = _circle_point(centre, radius, elapsed, period)
        send_pose(stack, "right_arm", target)
        now = time.monotonic()
        if now - last_send > 0.1:  # this test process stalled: the stream itself jumped ahead
            recovering_until = elapsed + 0.5
        last_send = now
        if elapsed > recovering_until:
            errors.append(pose_error(hand_pose(stack, "right_arm"), target)[0])
        time.sleep(1.0 / 30.0)
    speed = 2 * math.pi * radius / period
    # The lag is steady (about 16 mm at this speed); a stall of the controller can add a brief peak. Its bounds
    # (median 25 mm, p95 40 mm) are checked in the rig (tests/test_controller.py: 15.9 mm, and 51 mm with the
    # Cartesian speed limit below the circle's); here, seen through this observer on a loaded machine (29 mm once),
    # the hand must follow the stream: median under 40 mm, never 10 cm behind.
    lag = np.array(errors)
    assert np.median(lag) < 0.04 and lag.max() < 0.1, (
        f"lag median {np.median(lag) * 1e3:.1f} mm, p95 {np.percentile(lag, 95) * 1e3:.1f} mm, "
        f"max {lag.max() * 1e3:.1f} mm")
    # The commands' jerk is bounded in the deterministic rig (tests/test_stops.py), not here: over ROS a late tick
    # or a dropped observer message made a spike of it (fresh-clone run 3, 2026-12-15), and the IK's own steps are
    # not yet jerk-limited (issue 14: the strict xfails there).
    assert speed < CONFIG.cartesian.linear_velocity


def _circle_point(centre: np.ndarray, radius: float, t: float, period: float) -> np.ndarray:
    pose = centre.copy()
    angle = 2 * math.pi * t / period
    pose[:3, 3] += [0.0, radius * math.cos(angle) - radius, radius * math.sin(angle)]
    return pose


def test_joint_targets_respect_velocity_and_acceleration_limits(stack):
    go_ready(stack)
    target = READY["left_arm"] + np.array([-0.8, -0.6, 0.8, 1.0, 0.8, 1.2])
    caps = np.array([1.0, 3.0, 3.0, 2.0, 5.0, 5.0])  # the vendor's velocity field: a per-joint speed cap
    since = time.monotonic()
    send_joints(stack, "left_arm", target, caps)
    stack.wait_until(lambda: np.abs(stack.positions("left_arm") - target).max() < 5e-3 and all_holding(stack),
                     20.0, "the joint target")
    limits = CONFIG.left_arm
    with stack.lock:
        velocity = np.array([v[:6] for t, _stamp, v in stack.velocity["left_arm"] if t >= since])
    v_limit = np.minimum(np.array(limits.velocity), caps)
    # Measured speeds within the caps up to what CPU starvation of the simulator and the controller adds on a
    # shared machine (seen: 7 %); the commanded speeds are held to the caps exactly below.
    assert np.all(np.abs(velocity).max(axis=0) <= 1.25 * v_limit + 1e-3), (np.abs(velocity).max(axis=0), v_limit)
    # What the motors are told: the commanded velocity changes by at most a_max times the real period per tick
    # (the controller advances its plan by the time since the last tick, as the stamps show).
    with stack.lock:
        messages = [msg for t, msg in stack.commands["left_arm"] if t >= since]
    v_des = np.array([list(msg.v_des) for msg in messages])
    stamps = np.array([stamp_seconds(msg) for msg in messages])
    assert np.all(np.abs(v_des).max(axis=0) <= 1.05 * v_limit + 1e-6), (np.abs(v_des).max(axis=0), v_limit)
    commanded = (np.abs(np.diff(v_des, axis=0)) / (np.diff(stamps) + CLOCK_JITTER)[:, None]).max(axis=0)
    assert np.all(commanded <= 1.05 * np.array(limits.acceleration) + 1e-6), (commanded.round(2), limits.acceleration)
    # The measured acceleration is not asserted: on a shared 2-core machine the simulator and the controller are
    # starved of CPU now and then and the wrist servos (J6: kp 20, kd 0.4 on a few g·m²) ring, so the measured
    # wrist figure reached 3 × its limit in runs whose commands were within it.


def test_vendor_joint_names_reorder_and_torso_targets_move(stack):
    go_ready(stack)
    target = READY["torso"] + np.array([0.1, -0.1, 0.05, 0.2])
    names = list(reversed(GROUP_JOINTS["torso"]))
    send_joints(stack, "torso", target[::-1], names=names)
    stack.wait_until(lambda: np.abs(stack.positions("torso") - target).max() < 5e-3, 20.0, "the torso target")


@pytest.mark.parametrize("case, expected", [
    ("nan", "non-finite value"),
    ("quaternion", "quaternion norm"),
    ("frame", "unknown frame 'hand_link'"),
    ("out_of_order", "(out of order)"),  # a target's age counts only with clocks.clients_synchronised
    ("joint_name", "are not the 6 joints of left_arm"),
    ("joint_limit", "is outside"),
])
def test_bad_commands_are_rejected_and_change_nothing(stack, case, expected):
    go_ready(stack)
    if case == "out_of_order":  # premise: a stamped target where the hand is, taken and settled (the IK's settle)
        now = stack.node.get_clock().now().nanoseconds * 1e-9
        stack.publish(PoseStamped, "/motion_target/target_pose_arm_left",
                      pose_msg(hand_pose(stack, "left_arm"), stamp=now))
        stack.wait_until(lambda: stack.group("left_arm").has_target and all_holding(stack), 10.0,
                         "the stamped target where the hand is, taken and settled")
    before = stack.positions("left_arm").copy()
    pose = hand_pose(stack, "left_arm")
    pose[:3, 3] += [0.1, 0.0, 0.0]
    if case == "nan":
        msg = pose_msg(pose)
        msg.pose.position.y = float("nan")
    elif case == "quaternion":
        msg = pose_msg(pose)
        msg.pose.orientation.w *= 1.1
    elif case == "frame":
        msg = pose_msg(pose, frame="hand_link")
    elif case == "out_of_order":
        msg = pose_msg(pose, stamp=now - 2.0)
    if case.startswith("joint"):
        names = [f"left_arm_joint{i}" for i in range(1, 6)] + ["left_wrist"] if case == "joint_name" else ()
        positions = READY["left_arm"] + (np.array([0, 5.0, 0, 0, 0, 0]) if case == "joint_limit" else 0.0)
        send_joints(stack, "left_arm", positions, names=names)
    else:
        stack.publish(PoseStamped, "/motion_target/target_pose_arm_left", msg)
    stack.wait_until(lambda: expected in stack.last_rejection(), 5.0,
                     f"the rejection '{expected}' in the status")
    time.sleep(0.5)
    np.testing.assert_allclose(stack.positions("left_arm"), before, atol=2e-3)
    assert all_holding(stack)


def test_gripper_strokes_are_rate_limited_and_reach_the_gripper(stack):
    from std_msgs.msg import Float32

    strokes, arrivals, feedback = [], [], []

    def on_stroke(msg: Float32) -> None:
        strokes.append(msg.data)
        arrivals.append(time.monotonic())

    stack.node.create_subscription(Float32, "/motion_control/position_control_gripper_left", on_stroke, 100)
    stack.node.create_subscription(JointState, "/hdas/feedback_gripper_left",
                                   lambda m: feedback.append(m.position[0]), 100)
    stack.wait_until(lambda: strokes and feedback, 5.0, "gripper commands and feedback")
    count = len(strokes)
    stack.publish(Float32, "/r1_wbc/target_gripper_left", Float32(data=60.0))
    stack.wait_until(lambda: abs(feedback[-1] - 60.0) < 0.5, 10.0, "the gripper at 60 mm")
    steps = np.abs(np.diff(strokes[count - 1:]))
    gaps = np.diff(arrivals[count - 1:])
    # Set points go out at publish.gripper_rate_hz, each within the stroke rate times the time since the one
    # before. The messages carry no stamp: their arrival times stand in, with 50 ms for delivery jitter.
    assert np.all(steps <= CONFIG.gripper.stroke_rate_mm_s * (gaps + 0.05)), steps.max()
    stack.publish(Float32, "/r1_wbc/target_gripper_left", Float32(data=150.0))
    stack.wait_until(lambda: "150.0 mm is outside" in stack.last_rejection(),
                     5.0, "the rejected stroke")


def test_measured_hand_poses_are_published_in_torso_link4(stack, robot):
    poses = []
    stack.node.create_subscription(PoseStamped, "/motion_control/pose_ee_arm_right", poses.append, 10)
    stack.wait_until(lambda: len(poses) > 3, 5.0, "hand poses")
    msg = poses[-1]
    assert msg.header.frame_id == "torso_link4"
    expected = stack.robot.frame_pose(stack.configuration(), "right_gripper_link", "torso_link4")
    position = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
    np.testing.assert_allclose(position, expected.translation, atol=2e-3)
