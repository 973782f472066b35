"""Whole-body mobile manipulation over real ROS 2 against the simulated R1: hand targets in ``odom`` that move the base
(``/r1_wbc/base_follows_hands``), a far target with base motion off, and a hand held in the world
(``/r1_wbc/hold_in_world_left``) while ``/cmd_vel`` turns and drives the base.

The truth is the simulator's own base pose (``/sim/base_pose``) composed with the forward kinematics of the fed-back
joints; the controller sees only the driver's feedback and its own odometry. Here the hand is checked in odom (the
odometry's base pose with the same FK: what the controller can be asked to hold) to the issue's bounds with the base
at rest, and in the true world to the odometry's drift on top: on this shared machine a stall of the simulator longer
than the odometry's gap limit (0.1 s) loses that stretch of motion, 3 cm in one run. The bounds in the true world and
during the motion are the rig's (tests/test_mobile_manipulation.py: exact odometry, a simulated clock)."""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped, Twist
from harness import Stack
from std_srvs.srv import SetBool
from test_e2e_base import BaseWatch

from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GRIPPER_FRAMES, matrix_quaternion, planar_pose

CONFIG = load_config()
LIMITS = CONFIG.chassis


@pytest.fixture
def mobile(tmp_path):
    """A stack of its own for each test: each starts from the ready pose with the base at the odometry's origin."""
    with Stack(tmp_path) as stack:
        watch = BaseWatch(stack)
        stack.wait_for_commands()
        stack.wait_until(lambda: watch.truth and watch.odom, 10.0, "base poses and odometry")
        yield stack, watch


# What the odometry may have drifted from the truth over these tests' motion, m and rad: 5.7 cm and 0.14 rad (8°) seen
# once on this loaded machine (feedback gaps beyond the odometry's 0.1 s are not integrated); a hand not held in the
# world, or a target not reached, is still told apart (0.7 m, 1 m)
DRIFT = (0.2, np.radians(15.0))


def true_hand(stack: Stack, watch: BaseWatch, arm: str = "left_arm", frame: str = "truth") -> np.ndarray:
    """The hand in the simulator's world (4×4): its true base pose times the FK of the latest fed-back joints; with
    ``frame="odom"``: in odom, the odometry's base pose instead."""
    hand = stack.robot.frame_pose(stack.configuration(), GRIPPER_FRAMES[arm]).homogeneous
    return planar_pose(*watch.last(frame)) @ hand


def true_track(stack: Stack, watch: BaseWatch, since_stamp: float, arm: str = "left_arm") -> np.ndarray:
    """The hand's positions in the simulator's world (m, N×3) at each fed-back sample of ``arm`` stamped after
    ``since_stamp``: the FK of that sample (with the torso's nearest in stamp) composed with the true base pose of the
    same stamp. The simulator stamps both with the time of the physics step they come from, so that a pose and the
    joints are paired as they were, however late either arrived; samples without a base pose within
    :data:`SAME_STEP` of their stamp are left out."""
    stamps, positions = stack.hand_track(arm, since_stamp)
    with watch.lock:
        truth = np.array([pose for pose in watch.truth if pose[0] >= since_stamp - 0.1])
    nearest = np.clip(np.searchsorted(truth[:, 0], stamps), 1, len(truth) - 1)
    nearest = np.where(np.abs(truth[nearest - 1, 0] - stamps) < np.abs(truth[nearest, 0] - stamps), nearest - 1,
                       nearest)
    paired = np.abs(truth[nearest, 0] - stamps) <= SAME_STEP
    return np.array([(planar_pose(*pose[1:]) @ np.append(position, 1.0))[:3]
                     for pose, position in zip(truth[nearest[paired]], positions[paired])]).reshape(-1, 3)


SAME_STEP = 1e-4  # s: a base pose and a joint sample this near in stamp come from the same physics step (1 ms)


def drift(watch: BaseWatch) -> str:
    return f"odometry {np.round(watch.last('odom'), 3)} against the true {np.round(watch.last('truth'), 3)}"


def errors(pose: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    return (float(np.linalg.norm(pose[:3, 3] - target[:3, 3])),
            float(np.linalg.norm(pin.log3(pose[:3, :3].T @ target[:3, :3]))))


def pose_message(pose: np.ndarray, frame: str) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pose[:3, 3])
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = matrix_quaternion(pose[:3, :3])
    return msg


def at_rest(watch: BaseWatch) -> bool:
    return bool(np.all(np.abs(watch.true_twist(0.3)) < 1e-3))


def settle(stack: Stack, watch: BaseWatch) -> None:
    """Zero twists until the base is at rest (and the hands have caught up)."""
    deadline = time.monotonic() + 10.0
    while not at_rest(watch) and time.monotonic() < deadline:
        stack.publish(Twist, "/cmd_vel", Twist())
        time.sleep(0.05)
    assert at_rest(watch), f"the base did not come to rest: {watch.true_twist(0.3)}"
    time.sleep(1.0)


def switch(stack: Stack, name: str, on: bool) -> None:
    response = stack.call(SetBool, name, SetBool.Request(data=on))
    assert response.success, response.message


def far_target(stack: Stack, watch: BaseWatch) -> tuple[np.ndarray, np.ndarray]:
    """The left hand 1 m further forward: in odom (as the controller's odometry has the base now), and in the
    simulator's world."""
    target = true_hand(stack, watch, frame="odom")
    target[0, 3] += 1.0
    world = planar_pose(*watch.last("truth")) @ np.linalg.inv(planar_pose(*watch.last("odom"))) @ target
    return target, world


def stream_until(stack: Stack, msg: PoseStamped, topic: str, done, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        stack.publish(PoseStamped, topic, msg)  # 20 Hz, as a teleoperation client streams
        if done():
            return True
        time.sleep(0.05)
    return done()


def test_with_base_motion_off_a_far_target_in_odom_leaves_the_base_still(mobile):
    stack, watch = mobile
    start = watch.last("truth")
    target, _world = far_target(stack, watch)
    msg = pose_message(target, "odom")
    stream_until(stack, msg, "/motion_target/target_pose_arm_left",
                 lambda: bool(stack.group("left_arm").limited_by), 10.0)
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        stack.publish(PoseStamped, "/motion_target/target_pose_arm_left", msg)
        time.sleep(0.05)
    assert np.linalg.norm(watch.last("truth") - start) < 2e-3, (start, watch.last("truth"))
    left = stack.group("left_arm")
    assert left.target_frame == "odom" and left.limited_by, (left.target_frame, left.limited_by)
    assert not stack.controller_status.chassis.follows_hands


# Over ROS the base-following IK once diverged in some runs (the hand 0.5-1.4 m and 70-90 deg off, the base turned
# away), never in the rig. It has not since the IK's steps stopped alternating between none and two on a jittering
# loop (10d3bc3; 8 of 8 runs on 2026-12-24, 4 of them with another suite running): no longer an expected failure.
def test_a_far_target_in_odom_is_reached_with_the_base_when_it_follows_hands(mobile):
    stack, watch = mobile
    switch(stack, "/r1_wbc/base_follows_hands", True)
    try:
        start = watch.last("truth")
        target, world = far_target(stack, watch)
        msg = pose_message(target, "odom")
        since = time.monotonic()
        driven = stream_until(stack, msg, "/motion_target/target_pose_arm_left",
                              lambda: stack.controller_status.chassis.driven_by == "hand targets", 10.0)
        assert driven, f"the hand targets never drove the base: {stack.controller_status.chassis}"
        def there() -> bool:
            return at_rest(watch) and errors(true_hand(stack, watch, frame="odom"), target)[0] < 5e-3

        reached = stream_until(stack, msg, "/motion_target/target_pose_arm_left", there, 40.0)
        position, orientation = errors(true_hand(stack, watch, frame="odom"), target)
        assert reached, f"{position * 1e3:.1f} mm, {math.degrees(orientation):.2f} deg off in odom after " \
                        f"{time.monotonic() - since:.0f} s; {drift(watch)}"
        assert orientation < math.radians(2.0), math.degrees(orientation)
        position, orientation = errors(true_hand(stack, watch), world)
        assert position < DRIFT[0] and orientation < DRIFT[1], \
            f"{position * 1e3:.1f} mm, {math.degrees(orientation):.2f} deg off in the true world; {drift(watch)}"
        assert watch.last("truth")[0] - start[0] > 0.5, "the base should have carried the hand most of the way"
        with watch.lock:
            sent = [msg for stamp, msg in watch.commands if stamp >= since]
        steering = np.array([list(m.p_des) for m in sent])
        wheels = np.array([list(m.v_des) for m in sent])
        assert np.abs(steering).max() <= LIMITS.steering_limit + 1e-9
        assert np.abs(wheels).max() <= LIMITS.max_wheel_speed + 1e-9
    finally:
        switch(stack, "/r1_wbc/base_follows_hands", False)


def test_a_hand_held_in_the_world_stays_while_cmd_vel_turns_and_drives_the_base(mobile):
    stack, watch = mobile
    hand = stack.robot.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"]).homogeneous
    out = hand.copy()
    out[:3, 3] += [0.3, 0.0, 0.3]  # out in front: at the ready pose the hand hangs beside the lower torso
    msg = pose_message(out, "base_link")
    reached = stream_until(stack, msg, "/motion_target/target_pose_arm_left",
                           lambda: np.linalg.norm(stack.hand_position("left_arm") - out[:3, 3]) < 2e-3, 20.0)
    assert reached, f"the hand did not get out in front: {stack.group('left_arm').limited_by!r}"
    stack.wait_until(lambda: stack.group("left_arm").mode == "hold", 20.0, "the hand out in front, settled")
    switch(stack, "/r1_wbc/hold_in_world_left", True)
    try:
        held, held_odom = true_hand(stack, watch), true_hand(stack, watch, frame="odom")
        since = watch.sim_time()
        for twist, done in (((0.0, 0.0, -0.4), lambda s: watch.last("truth")[2] - s[2] <= -math.pi / 2),
                            ((0.2, 0.0, 0.0), lambda s: np.hypot(*(watch.last("truth")[:2] - s[:2])) >= 0.3)):
            start = watch.last("truth")
            msg = Twist()
            msg.linear.x, msg.linear.y, msg.angular.z = twist
            deadline = time.monotonic() + 30.0
            while not done(start) and time.monotonic() < deadline:
                stack.publish(Twist, "/cmd_vel", msg)
                time.sleep(0.05)
            assert done(start), f"the base did not get there: {watch.last('truth')}, " \
                                f"{stack.controller_status.chassis.limited_by!r}"
            settle(stack, watch)
        def held_there() -> bool:  # the arms catch up with their commands once the base stands (seconds)
            position, orientation = errors(true_hand(stack, watch, frame="odom"), held_odom)
            return position < 0.01 and orientation < math.radians(2.0)

        deadline = time.monotonic() + 10.0
        while not held_there() and time.monotonic() < deadline:
            time.sleep(0.1)
        position, orientation = errors(true_hand(stack, watch, frame="odom"), held_odom)
        assert position < 0.01 and orientation < math.radians(2.0), \
            f"{position * 1e3:.1f} mm, {math.degrees(orientation):.2f} deg off its pose in odom"
        position, orientation = errors(true_hand(stack, watch), held)
        assert position < DRIFT[0] and orientation < DRIFT[1], \
            f"{position * 1e3:.1f} mm, {math.degrees(orientation):.2f} deg off in the true world; {drift(watch)}"
        # During the motion, every fed-back sample with the true base pose of its own physics step (true_track): the
        # hand's distance from where it was held in the true world. The rig's bound is 1 cm (a simulated clock, with
        # steady and with jittered ticks); over ROS 7.4, 8.3, 13.4 and 23.5 mm were measured at worst on a quiet
        # machine (p50 1.0-2.6 mm, the worst in the translation, where the arm takes back 0.3 m), against 25-93 mm
        # (p50 5-7 mm) before each IK step placed the base at its own time; with another test suite running on the
        # two cores, 86 mm once in four runs. So the bound here is the one that noise does not break: held or not is
        # still told apart (a hand carried along by the turn would end some 0.7 m away).
        track = true_track(stack, watch, since)
        assert len(track) > 100, f"{len(track)} fed-back samples paired with a true base pose"
        worst = float(np.max(np.linalg.norm(track - held[:3, 3], axis=1)))
        assert worst < 0.1, f"{worst * 1e3:.1f} mm off while the base moved"
        left = stack.group("left_arm")
        assert left.held_in_world and left.target_frame == "odom"
    finally:
        switch(stack, "/r1_wbc/hold_in_world_left", False)
