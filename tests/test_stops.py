"""How motion ends, in the deterministic in-process rig: every way a fast motion ends other than at its goal (stale
feedback, a driver fault, the e-stop, a critical battery, a refused IK step, a joint limit under the IK) is a
jerk-limited stop, and the IK's own output is acceleration- and jerk-limited like every other motion. The cases that
go through the IK's own steps are expected failures (:data:`IK_NOT_JERK_LIMITED`, strict: they fail the run once they
pass).

The measure is the commands as sent: per tick, the change of ``v_des`` against ``a_max·period`` and the change of the
implied acceleration ``Δv_des/period`` against ``j_max·period``, for every joint of torso and arms (the configured
limits; a 5 % allowance for the sampling)."""

from __future__ import annotations

import numpy as np
import pytest
from rig import CONFIG, ROBOT, Rig, ready

from r1_wbc.control.commands import EmergencyStop, FreeDrive, joint_target, pose_request
from r1_wbc.control.controller import Mode
from r1_wbc.robot.config import R1Config, load_config
from r1_wbc.robot.model import MOTOR_GROUPS

DT = 1.0 / CONFIG.control_rate_hz
ALLOWANCE = 1.05
FAST = 0.3  # rad/s: the motion a transition interrupts is at least this fast
# Open in issue 14: the IK's own steps are not jerk-limited, and the torso under the IK steps v_des by up to 19 ×
# a_max·period where a constraint or a paused arm turns it. A Ruckig tracker after the IK was tried and withdrawn:
# a follower under the same limits fell up to 1.3 rad behind the IK near the wrist singularity, so the commands
# left the path the IK had checked for collisions and torque (the torso then fell against its torque limit). A hard
# acceleration and jerk box on each step of the IK's QP was tried and withdrawn too: these cases then pass, but a
# one-step QP that carries momentum overshoots and wanders where the wrist nears its singularity (the ready pose's
# J5 = 0): a 14 cm hand move swung the wrist at 3.3 rad/s and ended in an infeasible QP at a collision margin, and
# the streamed circle of test_controller lost its target (lag 0.26 m). It needs a horizon (MPC) or an
# acceleration-level IK with task-space damping.
# Tried on 2026-12-24 and withdrawn (the figures from the rig, per scenario of this file): the steps chatter
# (v_des flips sign every tick) wherever a hand's error exceeds what the QP's box (velocity limits scaled by the
# collision damper, the narrowed joint limits) lets one step deliver: the solution jumps between vertices of the box
# (the joint-limit reach below: |Δv_des| up to 10 rad/s in a tick, 272 reversals; the 0.35 m low reach: 1,660, with
# the torso's feedforward 54 times beyond its torque limit). Clamping the error each hand task sees to
# v_cart·dt·√(damper scale) (and regularisation 0.01) calms every scenario (|Δv_des| ≤ 0.07 rad/s, ≤ 2 reversals,
# the base-press chatter included) but the hand then lags its smoothed target by up to 0.34 m in a fast reach
# (0.1 m unclamped), a hand inside a margin is not out and back on target in 5 s, and the hold in world of
# test_mobile_manipulation ends 11 mm off (limit 10). The lag is kinematic: at the ready pose (J4 = J5 = J6 = 0, the
# wrist singular) the arm alone moves its hand up 5 mm at a fixed orientation by only 12 % in a step, so that motion
# needs the torso, whose steps cost more. Adding an acceleration box to every group gets the accelerations to
# 1.0–1.4 × a_max·period; a jerk box makes QPs infeasible. Levenberg–Marquardt damping (weight ∝ the hands' error)
# alone does not calm the box chatter. A clamp that lets the hand catch up (the smoothing slowed by the lag, say)
# is the next thing to try.
# Tried on 2026-12-25 and withdrawn (rig figures; the patches are described in issue 14's note of that day): with the
# QP's static-load rows in (since then), (a) every group's step within a_max·dt of its last velocity, (b) each hand
# asking its target's own motion in full plus at most c of the error the last step left (c = the Cartesian
# smoothing's speeds × dt, × k), and (c) the collision damper slowing a joint no faster than a_max allows, give
# every scenario here |Δv_des| ≤ 1.00 × a_max·period and ≤ 50 reversals (jerk still up to 40 × j_max·period: the
# steps' acceleration jumps between the box's edges). But the outcome of a reach depends on k chaotically: k = 1
# reaches both two-handed targets, and the held hand of test_mobile_manipulation ends 60 mm off and the streamed
# circle lags 65 mm (the capped ask pulls too weakly where the torso's motion cost resists); k = 10 holds and tracks
# them and stalls the reaches 130–140 mm short (a collision margin, the torso's share); k = 2, 3 and 6 fail one or
# the other. A first-order task instead (asking 1 − exp(−dt/τ) of the error, τ = 25 ms) calms the chatter as well
# but lets a hand without a target drift 13 mm while the other reaches (deadbeat: 0.1 mm). A jerk box with a
# fallback to the acceleration box on an infeasible QP made the accelerations worse (6–9 × a_max·period at the
# fallbacks). A Ruckig follower after the IK keeps every limit but lags the chattering IK by up to 2 rad. What stays
# open is a horizon (an MPC over a few steps) or an acceleration-level IK whose tasks are PD laws.
IK_NOT_JERK_LIMITED = pytest.mark.xfail(strict=True, reason="issue 14: the IK's own steps are not jerk-limited")


def step_ratios(rig: Rig, group: str, start: int) -> tuple[float, float]:
    """The largest ``|Δv_des| / (a_max·period)`` and ``|Δa| / (j_max·period)`` of ``group``'s commands from index
    ``start`` on (``a = Δv_des/period``); both at most 1 within the limits."""
    section = rig.config.group(group)
    velocity = np.array([command.v_des for command in rig.sent[group][start:]])
    periods = np.diff(np.array(rig.stamps[group][start:]))[:, None]
    change = np.diff(velocity, axis=0)
    acceleration = change / periods
    jerk_steps = np.abs(np.diff(acceleration, axis=0)) / (section.array("jerk") * periods[1:])
    return float((np.abs(change) / (section.array("acceleration") * periods)).max()), float(jerk_steps.max())


def assert_smooth(rig: Rig, start: dict[str, int], what: str) -> None:
    for group in MOTOR_GROUPS:
        acceleration, jerk = step_ratios(rig, group, start[group])
        assert acceleration <= ALLOWANCE, f"{what}: {group} v_des stepped {acceleration:.2f} × a_max·period"
        assert jerk <= ALLOWANCE, f"{what}: {group} acceleration stepped {jerk:.2f} × j_max·period"
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0, "the controller, not the guard, keeps the commands inside the limits"


def marks(rig: Rig) -> dict[str, int]:
    return {group: len(rig.sent[group]) for group in MOTOR_GROUPS}


def speed(rig: Rig, group: str) -> float:
    return float(np.abs(rig.sent[group][-1].v_des).max())


def at_rest(rig: Rig, group: str) -> bool:
    return not np.any(rig.sent[group][-1].v_des)


def joint_move(rig: Rig) -> None:
    """A large left-arm joint move, left 0.3 s in (at speed)."""
    target = np.add(CONFIG.ready_pose["left_arm"], [-1.2, -0.8, 0.9, 0.0, 0.0, 0.0])
    assert rig.command(joint_target(CONFIG, "left_arm", [], list(target), [])).accepted
    rig.tick(round(0.3 / DT))


def hand_reach(rig: Rig, distance: float, seconds: float) -> np.ndarray:
    """A left-hand target ``distance`` m forward, left ``seconds`` in; returns the target (m, base_link)."""
    target = ROBOT.frame_pose(rig.state.q, "left_gripper_link").translation + [distance, 0.0, 0.0]
    assert rig.command(pose_request(ROBOT, "left_arm", "base_link", target, np.zeros(4))).accepted
    rig.tick(round(seconds / DT))
    return target


def stale_feedback(rig: Rig) -> None:
    rig.silent = {"left_arm"}


def driver_fault(rig: Rig) -> None:
    rig.driver_errors["left_arm"] = {"left_arm_joint2": 5}  # excessive torque


def emergency_stop(rig: Rig) -> None:
    rig.queue(EmergencyStop("test"))


def battery_critical(rig: Rig) -> None:
    rig.plant.set_state_of_charge(CONFIG.battery.critical_charge - 2.0)


@pytest.mark.parametrize("interrupt", [stale_feedback, driver_fault, emergency_stop, battery_critical])
def test_a_fast_joint_move_that_is_interrupted_stops_jerk_limited(interrupt):
    rig = ready()
    joint_move(rig)
    assert speed(rig, "left_arm") > FAST, "the move must be under way at speed"
    start = marks(rig)
    interrupt(rig)
    rig.tick(round(1.0 / DT))
    assert at_rest(rig, "left_arm"), "the arm must have come to rest"
    assert_smooth(rig, start, interrupt.__name__)


@pytest.mark.parametrize("interrupt", [stale_feedback, driver_fault, emergency_stop, battery_critical])
def test_a_fast_hand_motion_that_is_interrupted_stops_jerk_limited(interrupt):
    """The whole motion under the IK stops, the torso with the arm (stale feedback and a driver fault on the left
    arm used to leave the torso under the IK, which turned it to serve the other hand alone: its acceleration
    stepped by 10.2 and 2.6 × j_max·period)."""
    rig = ready()
    hand_reach(rig, 0.4, 0.8)
    assert speed(rig, "left_arm") > FAST, "the hand must be under way at speed"
    assert speed(rig, "torso") > 0.01, "the torso must be in the motion"
    start = marks(rig)
    interrupt(rig)
    rig.tick(round(1.0 / DT))
    assert at_rest(rig, "left_arm") and at_rest(rig, "torso"), "the arm and the torso must have come to rest"
    assert_smooth(rig, start, interrupt.__name__)


def test_a_reach_paused_by_stale_feedback_resumes_as_a_whole_when_it_returns():
    rig = ready()
    target = hand_reach(rig, 0.4, 0.8)
    start = marks(rig)
    rig.silent = {"left_arm"}  # for less than safety.feedback_lost_timeout (0.5 s): a pause, not a lost arm
    rig.tick(round(0.3 / DT))
    assert rig.controller.paused_with == {"torso", "right_arm"}, "the torso and the other arm pause with it"
    assert_smooth(rig, start, "paused reach")
    rig.silent = set()
    rig.tick(round(5.0 / DT))  # (the IK's steps from rest are not jerk-limited: IK_NOT_JERK_LIMITED)
    assert not rig.controller.frozen and not rig.controller.paused_with
    reached = ROBOT.frame_pose(rig.state.q, "left_gripper_link").translation
    assert np.linalg.norm(reached - target) < 5e-3, f"{np.linalg.norm(reached - target) * 1e3:.1f} mm off"


def _reach_config(overrides: dict) -> R1Config:
    return load_config(model=ROBOT, overrides=overrides)


LOW_TORQUE_SHARE = {"ik": {"arm_static_torque_share": 0.35}}  # J3 crosses 35 % of 9 Nm in the reach
J1_STOP = {"left_arm": {"position_lower": [1.2, *CONFIG.left_arm.position_lower[1:]]}}  # reached at about 0.6 rad/s


@IK_NOT_JERK_LIMITED
@pytest.mark.parametrize("overrides, cause", [(LOW_TORQUE_SHARE, "torque limit"), (J1_STOP, "joint limit")],
                         ids=["refused-ik-step", "joint-limit"])
def test_the_ik_stopped_by_a_limit_slows_down_jerk_limited(overrides, cause):
    rig = Rig(_reach_config(overrides))
    rig.tick(20)
    start = marks(rig)
    hand_reach(rig, 0.8, 2.5)
    assert rig.controller.modes["left_arm"] == Mode.IK
    reason = rig.controller.ik_status(rig.now).hands["left_arm"].reason
    assert reason.startswith(cause), f"the reach should end at the {cause}, not at: {reason!r}"
    assert max(np.abs(c.v_des).max() for c in rig.sent["left_arm"][start["left_arm"]:]) > FAST
    assert_smooth(rig, start, cause)
    lower = rig.config.left_arm.position_lower
    assert min(c.p_des[0] for c in rig.sent["left_arm"][start["left_arm"]:]) >= lower[0] - 1e-9


def test_a_refused_ik_step_brakes_at_the_acceleration_limit():
    """The reach of the refused-IK-step case: in every tick whose IK step the static torque guard refuses, the
    groups the IK moves change their velocity by at most a_max·period (they brake), where they used to stop in one
    tick (42 × a_max·period on the left arm, 19 on the torso)."""
    rig = Rig(_reach_config(LOW_TORQUE_SHARE))
    rig.tick(20)
    target = ROBOT.frame_pose(rig.state.q, "left_gripper_link").translation + [0.8, 0.0, 0.0]
    assert rig.command(pose_request(ROBOT, "left_arm", "base_link", target, np.zeros(4))).accepted
    refused = 0
    for _ in range(round(2.5 / DT)):
        before = {group: rig.controller.v_c[group].copy() for group in MOTOR_GROUPS}
        rig.tick(1)
        if not rig.controller.torque_limited:
            continue
        refused += 1
        for group in MOTOR_GROUPS:
            change = np.abs(rig.controller.v_c[group] - before[group])
            ratio = float((change / (rig.config.group(group).array("acceleration") * DT)).max())
            assert ratio <= ALLOWANCE, f"{group}: a refused step changed v_des by {ratio:.2f} × a_max·period"
    assert refused > 20, f"the guard refused only {refused} steps: not the case this test is about"


@IK_NOT_JERK_LIMITED
def test_a_hand_motion_under_the_ik_is_acceleration_and_jerk_limited():
    """A reach and a turn, with the hand streaming from rest to 0.5 m/s and the torso joining in: the IK's steps
    turn sharply where the wrist nears its singularity; the commands do not."""
    rig = ready()
    start = marks(rig)
    pose = ROBOT.frame_pose(rig.state.q, "left_gripper_link")
    target = pose.translation + [0.3, 0.1, -0.35]
    assert rig.command(pose_request(ROBOT, "left_arm", "base_link", target, np.zeros(4))).accepted
    rig.tick(round(3.0 / DT))
    assert max(np.abs(c.v_des).max() for c in rig.sent["left_arm"][start["left_arm"]:]) > FAST
    assert max(np.abs(c.v_des).max() for c in rig.sent["torso"][start["torso"]:]) > 0.01, "the torso joins in"
    assert_smooth(rig, start, "hand motion")


def _reversals(rig: Rig, group: str, start: int) -> int:
    """How often the per-tick change of ``group``'s v_des reverses its sign between consecutive ticks, counting
    changes above a fifth of ``a_max·period`` only (a chattering IK reverses it every tick or two)."""
    velocity = np.array([command.v_des for command in rig.sent[group][start:]])
    change = np.diff(velocity, axis=0)
    big = np.sign(change) * (np.abs(change) > 0.2 * rig.config.group(group).array("acceleration") * DT)
    return int(np.sum(big[1:] * big[:-1] < 0))


def test_a_hand_pressed_against_the_base_does_not_chatter():
    """A position-only target 0.2 m below the left hand, which the gripper meets the base's collision margin on the
    way to: the IK holds the hand at the margin and slides along it, but its steps do not flip between two
    solutions. They did (the torso's v_des change reversed 376 times in 4 s and the arm's 956, t_ff stepped by up to
    72 Nm; over ROS the torso oscillated by 0.05 rad): placo linearises each pair at coal's witness points, and the
    gripper's cylinder lying parallel to the base's box has a segment of closest points, so the witness point jumped
    between its ends (the gripper as a row of balls: torso 3); and with the hand held at the margin the wrist's
    deadbeat step flipped between ± its slowed speed limit (the continuity cost: arm 5). With
    ``ik.continuity_weight`` 0 the arm reverses 366 times, with the gripper a cylinder the torso 53."""
    rig = ready()
    start = marks(rig)
    target = ROBOT.frame_pose(rig.state.q, "left_gripper_link").translation + [0.1, 0.0, -0.2]
    assert rig.command(pose_request(ROBOT, "left_arm", "base_link", target, np.zeros(4))).accepted
    rig.tick(round(4.0 / DT))
    status = rig.controller.ik.status()
    assert "base_link" in status.hands["left_arm"].reason, "the gripper must be held at the base's margin"
    for group in ("torso", "left_arm"):
        reversals = _reversals(rig, group, start[group])
        assert reversals <= 10, f"{group}: the IK's steps reversed {reversals} times in 4 s"


NARROW_J1 = {"left_arm": {"position_upper": [1.4, *CONFIG.left_arm.position_upper[1:]]},
             "ready_pose": {"left_arm": [1.3, *CONFIG.ready_pose["left_arm"][1:]]}}  # the arm stands at 1.56 rad


def _returns_inside(rig: Rig, start: dict[str, int], what: str) -> None:
    first = rig.sent["left_arm"][start["left_arm"]].p_des[0]
    assert first > 1.5, f"{what}: p_des must start where the joint is ({first:.3f} rad), not at the limit"
    assert rig.sent["left_arm"][-1].p_des[0] == pytest.approx(1.4), f"{what}: back inside the range"
    assert_smooth(rig, start, what)


def test_a_joint_outside_its_range_at_start_returns_inside_along_a_jerk_limited_move():
    rig = Rig(_reach_config(NARROW_J1))
    rig.tick(round(1.5 / DT))
    _returns_inside(rig, {group: 0 for group in MOTOR_GROUPS}, "start")


def test_leaving_free_drive_outside_the_range_returns_inside_along_a_jerk_limited_move():
    rig = Rig(_reach_config(NARROW_J1))
    assert rig.command(FreeDrive("left_arm", True)).accepted  # before the return from outside has gone far
    rig.tick(round(0.5 / DT))
    assert rig.state.position("left_arm")[0] > 1.5, "the arm should float where it stands, outside the range"
    start = marks(rig)
    assert rig.command(FreeDrive("left_arm", False)).accepted
    rig.tick(round(1.5 / DT))
    _returns_inside(rig, start, "leaving free-drive")
