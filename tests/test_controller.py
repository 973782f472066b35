"""The whole-body controller in the deterministic in-process rig (the MuJoCo plant, a simulated clock): motion as
the plant carries it out, and plans that advance by the real period."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from rig import CONFIG, ROBOT, Rig

from r1_wbc.control.commands import joint_target, pose_request
from r1_wbc.control.controller import GOAL_TORQUE_SHARE, JOINT_MOVE_CLEARANCE, Mode
from r1_wbc.control.events import Level
from r1_wbc.robot.config import load_config

DT = 1.0 / CONFIG.control_rate_hz
# Jerk limits ten times the configured ones, so that a move reaches its acceleration limits (with the configured
# jerk, equal in value to the acceleration, a move reaches them only after a second of ramping).
BRISK = load_config(model=ROBOT, overrides={"left_arm": {"jerk": list(10.0 * CONFIG.left_arm.array("jerk"))}})
FAR = np.clip(np.add(CONFIG.ready_pose["left_arm"], [-2.5, -1.5, 1.5, 2.5, -1.6, 1.8]),
              CONFIG.left_arm.position_lower, CONFIG.left_arm.position_upper)


def test_a_joint_move_at_its_limits_is_carried_out_within_them():
    """Measured by the plant, not read off the plan: the arm's joint speeds and accelerations stay within the
    configured limits (+5 %) while the move reaches them, and the arm arrives."""
    rig = Rig(BRISK)
    rig.tick(20)
    start = len(rig.velocity["left_arm"])
    assert rig.command(joint_target(BRISK, "left_arm", [], list(FAR), [])).accepted
    rig.tick(round(3.0 / DT))
    velocity = np.array(rig.velocity["left_arm"][start:])
    acceleration = np.diff(velocity, axis=0) / DT
    v_max, a_max = BRISK.left_arm.array("velocity"), BRISK.left_arm.array("acceleration")
    assert np.all(np.abs(acceleration).max(axis=0) >= 0.95 * a_max), "the move did not reach its limits"
    assert np.all(np.abs(velocity).max(axis=0) <= 1.05 * v_max), np.abs(velocity).max(axis=0) / v_max
    assert np.all(np.abs(acceleration).max(axis=0) <= 1.05 * a_max), np.abs(acceleration).max(axis=0) / a_max
    assert np.abs(rig.plant.joint_feedback("left_arm", 0.0).position - FAR).max() < 2e-3
    assert not rig.violations and rig.core.guard.corrected == 0


@pytest.mark.parametrize("late_every", [3, 7])
def test_late_ticks_catch_up_on_a_joint_move_instead_of_stretching_it(late_every):
    """Every ``late_every``-th tick comes three periods late: the move still ends when planned, and the commands
    on the late ticks are where the plan is at their real time."""
    rig = Rig()
    rig.tick(20)
    target = np.add(CONFIG.ready_pose["left_arm"], [0.6, -0.4, 0.5, 0.8, -0.5, 0.6])
    assert rig.command(joint_target(CONFIG, "left_arm", [], list(target), [])).accepted
    duration = rig.controller.motions["left_arm"].duration
    elapsed, ticks = DT, 0
    while rig.controller.modes["left_arm"] == Mode.JOINT_MOVE:
        period = 3 * DT if ticks % late_every == late_every - 1 else DT
        rig.tick(period=period)
        elapsed, ticks = elapsed + period, ticks + 1
        assert elapsed < duration + 1.0, "the move did not end"
    assert elapsed == pytest.approx(duration, abs=3 * DT), f"planned {duration:.3f} s, took {elapsed:.3f} s"
    np.testing.assert_allclose(rig.sent["left_arm"][-1].p_des, target, atol=1e-9)
    assert not rig.violations, rig.violations[:5]


def _streamed_circle_jerk(late_share: float) -> float:
    """Largest commanded joint jerk (rad/s³, right arm, over real time) while a hand follows a circle streamed at
    30 Hz, with ``late_share`` of the ticks three periods late."""
    rng = np.random.default_rng(0)
    rig = Rig()
    rig.tick(20)
    centre = ROBOT.frame_pose(rig.state.q, "right_gripper_link").homogeneous.copy()
    centre[:3, 3] += [0.1, 0.0, 0.1]

    def send(t: float) -> None:
        angle = 2.0 * np.pi * t / 4.0
        position = centre[:3, 3] + [0.0, 0.06 * np.cos(angle) - 0.06, 0.06 * np.sin(angle)]
        rig.queue(pose_request(ROBOT, "right_arm", "base_link", position, pin.Quaternion(centre[:3, :3]).coeffs()))

    send(0.0)
    rig.tick(400)
    start, t, next_send = len(rig.sent["right_arm"]), 0.0, 0.0
    while t < 6.0:
        if t >= next_send:
            send(t)
            next_send += 1.0 / 30.0
        period = 3 * DT if rng.random() < late_share else DT
        rig.tick(period=period)
        t += period
    start += 40  # the first 0.2 s: the IK's entry from hold (as in the end-to-end circle test)
    p_des = np.array([c.p_des for c in rig.sent["right_arm"][start:]])
    stamps = np.array(rig.stamps["right_arm"][start:])
    t_v = 0.5 * (stamps[1:] + stamps[:-1])
    velocity = np.diff(p_des, axis=0) / np.diff(stamps)[:, None]
    t_a = 0.5 * (t_v[1:] + t_v[:-1])
    acceleration = np.diff(velocity, axis=0) / np.diff(t_v)[:, None]
    return float(np.abs(np.diff(acceleration, axis=0) / np.diff(t_a)[:, None]).max())


def test_late_ticks_do_not_change_a_streamed_hand_motion():
    """The IK steps by the nominal period, as many steps as the time owed: with late ticks the commanded motion
    over real time is as smooth as with every tick on time (one IK step over each real period gave 100× the
    jerk)."""
    steady = _streamed_circle_jerk(0.0)
    late = _streamed_circle_jerk(0.1)
    assert late < 2.0 * steady, f"jerk {late:.0f} rad/s³ with late ticks, {steady:.0f} with none"


def test_a_streamed_circle_is_tracked_with_bounded_lag():
    """A hand target streamed at 30 Hz along a circle (6 cm radius, 4 s period): the simulated hand follows it with
    a steady lag (median under 25 mm, p95 under 40 mm, never 10 cm), measured on the plant's gripper link against
    the target of the same instant. The end-to-end test (tests/test_e2e_motion.py) shows the same over ROS 2; its
    bound was broken once by the observer's view of a loaded machine (29 mm)."""
    rig = Rig()
    rig.tick(20)
    centre = ROBOT.frame_pose(rig.state.q, "right_gripper_link").homogeneous.copy()
    centre[:3, 3] += [0.1, 0.0, 0.1]
    quaternion = pin.Quaternion(centre[:3, :3]).coeffs()

    def point(t: float) -> np.ndarray:
        angle = 2.0 * np.pi * t / 4.0
        return centre[:3, 3] + [0.0, 0.06 * np.cos(angle) - 0.06, 0.06 * np.sin(angle)]

    rig.queue(pose_request(ROBOT, "right_arm", "base_link", point(0.0), quaternion))
    rig.tick(round(3.0 / DT))  # at the circle's start
    lag, t, next_send = [], 0.0, 0.0
    while t < 8.0:
        if t >= next_send:
            rig.queue(pose_request(ROBOT, "right_arm", "base_link", point(t), quaternion))
            next_send += 1.0 / 30.0
        rig.tick()
        t += DT
        if t > 1.0:  # after the entry into the stream
            lag.append(float(np.linalg.norm(rig.plant.body_pose("right_gripper_link")[0] - point(t))))
    lag = np.array(lag)
    assert np.median(lag) < 0.025 and np.percentile(lag, 95) < 0.04 and lag.max() < 0.1, (
        f"lag median {np.median(lag) * 1e3:.1f} mm, p95 {np.percentile(lag, 95) * 1e3:.1f} mm, "
        f"max {lag.max() * 1e3:.1f} mm")
    assert not rig.violations, rig.violations[:5]


def _hand_move(periods: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and commanded right-arm positions (rad) of a one-shot, position-only hand target 8 cm away, ticked
    at ``periods``, from a pose with the wrist clear of its singularity. Time 0 is the tick before the one that
    applies the target (a motion starts from the state that tick commanded)."""
    rig = Rig()
    clear = np.add(CONFIG.ready_pose["right_arm"], [0.0, -0.3, 0.3, 0.0, 0.6, 0.0])
    assert rig.command(joint_target(CONFIG, "right_arm", [], list(clear), [])).accepted
    rig.tick(round(3.0 / DT))
    target = ROBOT.frame_pose(rig.state.q, "right_gripper_link").translation + [0.05, 0.05, -0.05]
    start = len(rig.sent["right_arm"])
    rig.queue(pose_request(ROBOT, "right_arm", "base_link", target, np.zeros(4)))
    for period in periods:
        rig.tick(period=float(period))
    times = np.array(rig.stamps["right_arm"][start:])
    return times - (times[0] - periods[0]), np.array([c.p_des for c in rig.sent["right_arm"][start:]])


def test_a_jittery_loop_moves_the_hand_along_the_same_path_in_time():
    """Ticks off by up to ±30 % of the period, and some three periods late: every command lies on the motion the
    steady loop commands at the same time (within 0.1 mrad; after the IK's first 50 ms, whose step out of rest no
    extrapolation follows)."""
    rng = np.random.default_rng(3)
    steady_t, steady_q = _hand_move(np.full(round(1.5 / DT), DT))
    count = round(1.2 / DT)
    periods = DT * (1.0 + 0.3 * rng.uniform(-1.0, 1.0, count)) * np.where(rng.random(count) < 0.05, 3.0, 1.0)
    times, commands = _hand_move(periods)
    inside = (times >= 0.05) & (times <= steady_t[-1])
    expected = np.array([np.interp(times[inside], steady_t, steady_q[:, j]) for j in range(6)]).T
    deviation = np.abs(commands[inside] - expected).max()
    assert np.abs(steady_q[-1] - steady_q[0]).max() > 0.1, "the hand target did not move the arm"
    assert deviation < 1e-4, f"the jittery loop's commands are {deviation * 1e3:.3f} mrad off the steady motion"


THROUGH_THE_TORSO = np.add(CONFIG.ready_pose["left_arm"], [0.0, 0.0, 1.5, 0.0, 0.0, 0.0])  # the hand sweeps past it


def _closest_along(rig: Rig, start: int) -> float:
    """The smallest distance (m) between the listed collision pairs over the configurations the plant went through
    since command ``start`` (Pinocchio + coal on the measured joints, every 10th tick)."""
    from test_e2e_motion import Collisions  # the tests' own distance model

    collisions = Collisions(ROBOT)
    positions = {g: np.array(CONFIG.ready_pose[g]) for g in ("torso", "left_arm", "right_arm")}
    closest = np.inf
    for command in rig.sent["left_arm"][start::10]:
        positions["left_arm"] = command.p_des
        closest = min(closest, collisions.min_distance(ROBOT.configuration(positions)))
    return float(closest)


def test_a_joint_move_through_a_collision_is_reported_before_it_starts():
    """The move is planned and checked before it starts: the left arm would sweep into the torso, and the warning
    names the pair; its commanded path does reach that deep into the torso's primitives (the tests' own distance
    model), so the warning is not a false alarm. (Not a refusal: the straight way back to ready from poses the IK
    reached also dips into the primitives, and refusing it would leave the arm with no way back.)"""
    rig = Rig()
    rig.tick(20)
    start = len(rig.sent["left_arm"])
    outcome = rig.command(joint_target(CONFIG, "left_arm", [], list(THROUGH_THE_TORSO), []))
    assert outcome.accepted, outcome
    warnings = [e.text for e in rig.events if e.level == Level.WARNING and "joint move" in e.text]
    assert warnings and "torso_link" in warnings[0] and "allowed: -30 mm" in warnings[0], rig.event_texts()
    rig.tick(400)
    assert _closest_along(rig, start) < JOINT_MOVE_CLEARANCE


def test_a_joint_move_to_the_ready_pose_is_not_reported():
    rig = Rig()
    rig.tick(20)
    assert rig.command(joint_target(CONFIG, "left_arm", [], list(CONFIG.ready_pose["left_arm"]), [])).accepted
    assert not [e for e in rig.events if "joint move:" in e.text], rig.event_texts()


def test_a_joint_move_to_a_pose_the_motors_cannot_hold_is_refused():
    """At the goal the torso would hold 221 Nm against gravity (limit 100 Nm, 90 % allowed): refused, naming the
    joint and the load, and the torso stays where it is."""
    rig = Rig()
    rig.tick(20)
    before = rig.state.position("torso").copy()
    goal = np.add(CONFIG.ready_pose["torso"], [1.0, 0.5, 0.0, 0.0])
    outcome = rig.command(joint_target(CONFIG, "torso", [], list(goal), []))
    assert not outcome.accepted and "torso_joint1 would hold" in outcome.message, outcome
    gravity = rig.controller.dynamics.gravity(ROBOT.configuration(
        {"torso": goal, "left_arm": CONFIG.ready_pose["left_arm"], "right_arm": CONFIG.ready_pose["right_arm"]}))
    load = abs(gravity[ROBOT.v_index["torso"]][0])
    assert load > GOAL_TORQUE_SHARE * CONFIG.torso.torque[0]
    rig.tick(100)
    np.testing.assert_allclose(rig.state.position("torso"), before, atol=2e-3)


def test_a_hand_target_beside_a_joint_move_into_the_torso_keeps_the_ik_feasible():
    """The left arm's joint move sweeps its gripper into the torso's primitives (warned, not refused) while the
    right hand takes a target: the IK, which cannot push that pair out (the left arm is the joint move's, the
    torso's speed damped near it), keeps every pair from coming closer instead of failing its QP, and the right
    hand gets there. (A soak logged 991 infeasible QPs in an hour, each a stop of the IK's groups.)"""
    rig = Rig()
    rig.tick(20)
    assert rig.command(joint_target(CONFIG, "left_arm", [], list(THROUGH_THE_TORSO), [])).accepted
    rig.tick(80)
    target = rig.controller.ik.hand_pose("right_arm", "base_link")
    target[:3, 3] += [0.1, -0.05, 0.1]
    assert rig.command(pose_request(ROBOT, "right_arm", "base_link", target[:3, 3], np.zeros(4))).accepted
    start = len(rig.events)
    rig.tick(600)
    assert not [e for e in rig.events[start:] if "IK failed" in e.text], rig.event_texts()[start:]
    assert rig.controller.ik.hand_error("right_arm")[0] < 3e-3
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0
