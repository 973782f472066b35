"""The safety supervisor in-process, in closed loop with the MuJoCo plant: guard, watchdogs, faults, e-stop, streams,
another controller; and a property-based test over random and adversarial command sequences (with shoves of the
robot, which drive free-drive arms beyond what the controller would command)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
import invariants
import random_commands
from rig import CONFIG, ROBOT, Rig, ready

from r1_wbc.control.commands import (BaseAccelerationLimits, BaseTwist, Command, CommandError, EmergencyStop,
                                     FreeDrive, SafetyReset, StrokeTarget, check_age, joint_target, pose_request)
from r1_wbc.control.controller import Mode
from r1_wbc.control.directives import Action
from r1_wbc.control.state import ChassisCommand, MotorCommand
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import ARMS, MOTOR_GROUPS
from r1_wbc.safety.guard import ChassisBounds, GroupBounds, OutputGuard
from r1_wbc.safety.supervisor import SafeState
from r1_wbc.sim.config import load_sim_config
from r1_wbc.sim.plant import R1Plant

DT = 1.0 / CONFIG.control_rate_hz
LIMITS = invariants.load_limits()  # the invariants read from the files, not from the guard's objects


def broken(group: str, command: MotorCommand, previous: np.ndarray | None, period: float) -> list[str]:
    return invariants.violations(LIMITS[group], {key: getattr(command, key) for key in invariants.FIELDS},
                                 previous, period)


def joints(group: str, positions, config=CONFIG):
    return joint_target(config, group, [], list(positions), [])


# --- the output guard -------------------------------------------------------------------------------------

def _hold_command(group: str, pose: np.ndarray) -> MotorCommand:
    n = len(pose)
    section = CONFIG.group(group)
    return MotorCommand(pose.copy(), np.zeros(n), section.array("kp"), section.array("kd"), np.zeros(n))


def test_guard_corrects_every_invariant_and_reports_each_episode_once():
    guard = OutputGuard(CONFIG)
    pose = np.array(CONFIG.ready_pose["left_arm"])
    guard.restart("left_arm", pose)
    bad = _hold_command("left_arm", pose)
    bad.p_des[0] = math.nan
    bad.p_des[1] = 50.0
    bad.v_des[2] = -1e9
    bad.kp[3] = 1e6
    bad.kd[4] = -1.0
    bad.t_ff[5] = math.inf
    bounds = GroupBounds.from_config(CONFIG, "left_arm")
    assert broken("left_arm", bad, pose, DT)
    previous, reports = pose, []
    for tick in range(3):
        sent = guard.motor("left_arm", bad, DT)
        reports += guard.end_tick()
        assert not broken("left_arm", sent, previous, DT), tick
        previous = sent.p_des
    assert sent.p_des[0] == pose[0], "a NaN p_des must hold the last value sent"
    assert sent.p_des[1] == pytest.approx(pose[1] + 3 * bounds.velocity[1] * DT), "p_des must ramp at v_max·period"
    assert sent.v_des[2] == -bounds.velocity[2] and sent.kp[3] == bounds.kp[3] and sent.kd[4] == 0.0
    assert sent.t_ff[5] == 0.0
    # One report per violation for the whole episode, each naming the joint, the value and the limit.
    assert len(reports) == 7, reports
    assert any(r.startswith("left_arm_joint2: p_des 50 outside joint limits") for r in reports)
    assert any("left_arm_joint2: p_des step" in r for r in reports)
    assert any(r.startswith("left_arm_joint4: kp 1e+06 outside configured kp") and "200" not in r for r in reports)
    assert guard.checked == 3 and guard.corrected == 3
    # A clean tick ends the episodes; the same violation later is a new episode, reported again.
    guard.motor("left_arm", _hold_command("left_arm", sent.p_des), DT)
    assert not guard.end_tick() and guard.corrected == 3
    guard.motor("left_arm", bad, DT)
    assert len(guard.end_tick()) == 7


def test_the_guard_step_bound_is_the_real_period():
    guard = OutputGuard(CONFIG)
    pose = np.array(CONFIG.ready_pose["torso"])
    guard.restart("torso", pose)
    step = CONFIG.torso.array("velocity") * 0.02
    sent = guard.motor("torso", _hold_command("torso", pose + step), 0.02)  # a late tick: 20 ms of motion is due
    np.testing.assert_allclose(sent.p_des, pose + step)
    assert guard.corrected == 0
    sent = guard.motor("torso", _hold_command("torso", pose + 3 * step), 0.005)
    np.testing.assert_allclose(sent.p_des, pose + step + CONFIG.torso.array("velocity") * 0.005)
    assert guard.corrected == 1


def test_guard_keeps_chassis_angles_in_range_and_wheels_under_the_maximum():
    guard = OutputGuard(CONFIG)
    bounds = ChassisBounds.from_config(CONFIG)
    first = guard.chassis(ChassisCommand(np.array([3.0, -3.0, math.nan]), np.array([9.0, math.nan, -9.0])),
                          np.zeros(3), DT)
    assert not invariants.chassis_violations(invariants.load_chassis_limits(), first.steering, first.wheel_speed,
                                             np.zeros(3), DT)
    np.testing.assert_allclose(first.wheel_speed, [2.0, 0.0, -2.0])
    assert np.all(np.abs(first.steering) <= bounds.rate * DT + 1e-12)
    assert any("steer_fl: steering 3 outside steering range" in r for r in guard.end_tick())
    assert guard.chassis(None, np.zeros(3), DT) is None


def test_a_stroke_outside_the_range_or_too_fast_is_limited():
    guard = OutputGuard(CONFIG)
    assert guard.stroke("left_gripper", 150.0, DT) == 100.0
    assert guard.stroke("left_gripper", math.nan, DT) == 100.0
    assert guard.stroke("left_gripper", 0.0, DT) == pytest.approx(100.0 - CONFIG.gripper.stroke_rate_mm_s * DT)


# --- watchdogs --------------------------------------------------------------------------------------------

def test_stale_feedback_holds_then_damps_and_resumes_without_a_jump():
    rig = ready()
    rig.command(joints("left_arm", np.add(CONFIG.ready_pose["left_arm"], [0.3, 0.0, 0.2, 0.0, 0.0, 0.0])))
    rig.tick(40)
    z = rig.hand_z()
    rig.silent = {"left_arm"}
    stale_ticks = math.ceil(CONFIG.safety.feedback_timeout / DT) + 1
    rig.tick(stale_ticks - 2)
    assert rig.safe("left_arm") == SafeState.OK, "held before the feedback timeout"
    rig.tick(2)
    assert rig.safe("left_arm") == SafeState.HOLD and "left_arm" in rig.controller.frozen
    assert rig.core.directives["left_arm"].action == Action.PAUSE
    rig.tick(math.ceil(0.4 / DT))  # the jerk-limited stop from the joint move
    held = rig.sent["left_arm"][-1].p_des
    rig.tick(2)
    np.testing.assert_array_equal(rig.sent["left_arm"][-1].p_des, held)
    assert not np.any(rig.sent["left_arm"][-1].v_des)
    rig.tick(math.ceil(CONFIG.safety.feedback_lost_timeout / DT))
    assert all(rig.safe(g) == SafeState.DAMPED for g in MOTOR_GROUPS), [rig.safe(g) for g in MOTOR_GROUPS]
    assert rig.chassis.locked is not None
    assert not rig.command(BaseTwist(0.1, 0.0, 0.0, "test")).accepted, "twists are refused without feedback"
    rig.tick(math.ceil(CONFIG.safety.gain_ramp_time / DT) + 1)
    kp = CONFIG.group("left_arm").array("kp")
    np.testing.assert_allclose(rig.sent["left_arm"][-1].kp, kp * CONFIG.safety.damped_kp_scale)
    np.testing.assert_allclose(rig.sent["left_arm"][-1].kd, CONFIG.group("left_arm").array("kd"))
    assert np.any(rig.sent["left_arm"][-1].t_ff != 0.0), "gravity must be kept in the damped hold"
    rig.tick(200)
    rig.silent = set()
    rig.tick(2 * math.ceil(CONFIG.safety.gain_ramp_time / DT) + 100)
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS)
    np.testing.assert_allclose(rig.sent["left_arm"][-1].kp, kp)
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0, "the controller, not the guard, keeps the commands inside the limits"
    assert z - rig.hand_z() < 0.01, f"the hand dropped {(z - rig.hand_z()) * 1e3:.1f} mm"


def test_a_restarted_driver_is_held_where_it_measures_the_arms_and_nothing_falls():
    """The end-to-end driver restart (tests/test_e2e_safety.py) where nothing stalls: all feedback stops for longer
    than ``feedback_lost_timeout`` (a damped hold, gravity kept), then a new driver (a new plant, its groups on
    their stand until commanded) reports the arms 0.1 rad from where the old one left them. The controller holds
    that pose: p_des moves there continuously while the gains ramp back, and neither gripper link falls 10 mm (the
    new driver takes the damped hold's set point, 0.1 rad away, as its first command: 5.3 mm measured)."""
    rig = ready()
    rig.silent = set(MOTOR_GROUPS) | {"chassis", "left_gripper", "right_gripper"}
    rig.tick(math.ceil(4.0 / DT))  # as long as the end-to-end test's simulator is down: the damped hold complete
    assert all(rig.safe(g) == SafeState.DAMPED for g in MOTOR_GROUPS)
    moved = {g: np.array(CONFIG.ready_pose[g]) + (0.0 if g == "torso" else 0.1) for g in MOTOR_GROUPS}
    moved["left_arm"][1] = moved["right_arm"][1] = CONFIG.ready_pose["left_arm"][1]  # J2 at its range edge
    sim = load_sim_config()
    rig.plant = R1Plant(ROBOT, sim.model_copy(update={"initial_pose": {g: list(v) for g, v in moved.items()}}))
    rig.silent = set()
    heights = {arm: [] for arm in ("left_arm", "right_arm")}
    for _ in range(math.ceil(3.0 / DT)):
        rig.tick()
        for arm in heights:
            heights[arm].append(rig.hand_z(arm))
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS), [rig.safe(g) for g in MOTOR_GROUPS]
    for group in MOTOR_GROUPS:
        np.testing.assert_allclose(rig.sent[group][-1].p_des, moved[group], atol=0.02)
        np.testing.assert_allclose(rig.sent[group][-1].kp, CONFIG.group(group).array("kp"))
    for arm, z in heights.items():
        assert z[0] - min(z) < 0.01, f"{arm}: the gripper link fell {(z[0] - min(z)) * 1e3:.1f} mm"
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0


def test_a_short_feedback_gap_pauses_a_joint_move_which_then_reaches_its_target():
    """Also a target sent during the pause is kept and started when feedback returns."""
    rig = ready()
    target = np.add(CONFIG.ready_pose["left_arm"], [0.3, 0.0, 0.2, 0.0, 0.0, 0.0])
    rig.command(joints("left_arm", target))
    rig.tick(40)
    rig.silent = {"left_arm"}
    rig.tick(math.ceil(CONFIG.safety.feedback_timeout / DT) + 10)
    assert rig.safe("left_arm") == SafeState.HOLD
    held = rig.sent["left_arm"][-1].p_des.copy()
    target = target + np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])  # a new target while paused: kept, started later
    assert rig.command(joints("left_arm", target)).accepted
    rig.tick(5)
    np.testing.assert_array_equal(rig.sent["left_arm"][-1].p_des, held)
    rig.silent = set()
    rig.tick(600)
    assert rig.safe("left_arm") == SafeState.OK and rig.controller.modes["left_arm"] == Mode.HOLD
    np.testing.assert_allclose(rig.controller.q_c["left_arm"], target, atol=1e-9)
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0


def test_a_feedback_gap_pauses_a_hand_motion_which_then_reaches_its_target():
    """Every group paused for 0.35 s (longer than the IK's settling time) during a hand reach: the reach goes on
    when feedback returns. (A pause with every IK group frozen counted as settled: the groups went to hold and the
    hand stayed 230 mm short, without a word; seen in the demo on a loaded machine.)"""
    rig = ready()
    start = ROBOT.frame_pose(rig.state.q, "left_gripper_link").translation
    target = start + np.array([0.25, 0.0, 0.1])
    assert rig.command(pose_request(ROBOT, "left_arm", "base_link", target, np.zeros(4))).accepted
    rig.tick(40)
    rig.silent = {"torso", "left_arm", "right_arm"}
    rig.tick(round(0.35 / DT))
    assert rig.safe("left_arm") == SafeState.HOLD and rig.controller.modes["left_arm"] == Mode.IK
    rig.silent = set()
    rig.tick(round(3.0 / DT))
    hand = ROBOT.frame_pose(ROBOT.configuration({g: rig.sent[g][-1].p_des for g in MOTOR_GROUPS}),
                            "left_gripper_link").translation
    assert np.linalg.norm(hand - target) < 2e-3, f"the hand stopped {np.linalg.norm(hand - target) * 1e3:.0f} mm short"
    assert not rig.violations, rig.violations[:5]


def test_a_stall_of_the_loop_itself_is_not_taken_for_lost_feedback():
    """After a stall of the process, the loop's first ticks run before the executor has delivered the feedback
    that waited meanwhile: that is not the driver's silence."""
    rig = ready()
    rig.now += 0.3  # the process stalled: no tick and no feedback processed for 300 ms
    rig.tick(2, feed=False)
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS)
    rig.tick(5)
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS)
    rig.tick(math.ceil(CONFIG.safety.feedback_timeout / DT) + 3, feed=False)  # but a silence of the driver is
    assert all(rig.safe(g) == SafeState.HOLD for g in MOTOR_GROUPS)


def test_late_feedback_counts_as_stale():
    rig = Rig(latency=0.5)  # every message arrives 500 ms after its stamp
    rig.tick(math.ceil(CONFIG.safety.feedback_timeout / DT) + 2)
    assert rig.safe("torso") == SafeState.HOLD
    assert "torso feedback 0.500 s late" in rig.supervisor.groups["torso"].reason


def test_a_driver_error_damps_the_group_refuses_targets_and_resets_once_cleared():
    rig = ready()
    z = rig.hand_z("right_arm")
    rig.driver_errors["right_arm"] = {"right_arm_joint2": 5}
    rig.tick()
    assert rig.safe("right_arm") == SafeState.DAMPED and rig.safe("left_arm") == SafeState.OK
    outcome = rig.command(joints("right_arm", CONFIG.ready_pose["right_arm"]))
    assert not outcome.accepted and "driver error 5 (excessive torque) on right_arm_joint2" in outcome.message
    outcome = rig.command(SafetyReset())
    assert not outcome.accepted and "still reports 5 (excessive torque)" in outcome.message
    rig.driver_errors["right_arm"] = {}
    rig.tick(10)
    assert rig.safe("right_arm") == SafeState.DAMPED, "a driver fault stays latched until reset"
    assert rig.command(SafetyReset()).accepted
    rig.tick(300)
    assert rig.safe("right_arm") == SafeState.OK and not rig.core.directives["right_arm"].refuse
    assert abs(z - rig.hand_z("right_arm")) < 0.01
    assert not rig.violations, rig.violations[:5]


def test_emergency_stop_ramps_the_base_down_damps_the_arms_and_latches():
    rig = ready()
    rig.command(BaseAccelerationLimits(0.2, 0.2, 0.2))  # a user's gentle limits do not slow the e-stop
    for _ in range(300):
        rig.queue(BaseTwist(0.8, 0.0, 0.0, "test"))
        rig.tick()
    moving = rig.chassis.commanded_twist[0]
    z = rig.hand_z()
    rig.command(EmergencyStop("test"))
    # From 0.8 m/s at 2.5 m/s² (jerk-limited at 10 m/s³): at rest within 0.32 + 0.25 s; allow a margin.
    rig.tick(round(0.8 / DT))
    assert moving > 0.1 and abs(rig.chassis.commanded_twist[0]) < 1e-6
    assert all(rig.safe(g) == SafeState.DAMPED for g in MOTOR_GROUPS)
    outcome = rig.command(BaseTwist(0.5, 0.0, 0.0, "test"))
    assert not outcome.accepted and "emergency stop" in outcome.message
    outcome = rig.command(FreeDrive("left_arm", True))
    assert not outcome.accepted and "emergency stop" in outcome.message
    rig.tick(400)
    assert rig.safe("left_arm") == SafeState.DAMPED, "the e-stop must stay latched"
    assert z - rig.hand_z() < 0.01
    assert rig.command(SafetyReset()).accepted
    rig.tick(5)
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS)
    assert rig.command(BaseTwist(0.2, 0.0, 0.0, "test")).accepted
    assert not rig.violations, rig.violations[:5]


def test_an_arm_guided_past_its_end_stop_is_held_inside_the_urdf_range_by_the_emergency_stop():
    """Found by the hour-long soak: an arm in free-drive against its end stop reads micro-radians past the URDF's
    range (the plant's joint limit is a soft constraint, like an encoder past a hard stop); the e-stop's damped hold
    then held p_des there, outside the range with kp > 0, for 1.4 s until its reset. Here the plant's shoulder is put
    50 µrad past its upper limit while in free-drive."""
    rig = ready()
    assert rig.command(FreeDrive("left_arm", True)).accepted
    joint = rig.plant.qpos_adr["left_arm"][1]
    upper = ROBOT.limits("left_arm").upper[1]
    for _ in range(round(0.3 / DT)):
        rig.plant.data.qpos[joint] = upper + 5e-5
        rig.tick()
    assert rig.state.position("left_arm")[1] > upper + 1e-5, "premise: the shoulder reads past its URDF limit"
    rig.command(EmergencyStop("test"))
    for _ in range(round(0.5 / DT)):
        rig.plant.data.qpos[joint] = upper + 5e-5
        rig.tick()
    assert rig.safe("left_arm") == SafeState.DAMPED
    p_des = np.array([command.p_des[1] for command in rig.sent["left_arm"][-round(0.5 / DT):]])
    assert np.all(p_des <= upper + 1e-9), f"p_des {p_des.max() - upper:.1e} rad past the URDF limit"
    assert not rig.violations, rig.violations[:5]


def test_a_stopped_target_stream_brakes_instead_of_going_on():
    config = load_config(model=ROBOT, overrides={"safety": {"stream_timeout": 0.1}})
    rig = ready(config)
    start = rig.controller.q_c["left_arm"].copy()
    far = start + np.array([1.2, 0.0, 0.6, 0.0, 0.0, 0.0])
    for _ in range(5):  # a stream at 50 Hz of a target that leads far ahead
        rig.queue(joints("left_arm", far, config))
        rig.tick(4)
    rig.tick(math.ceil(config.safety.stream_timeout / DT) + 400)
    assert rig.controller.modes["left_arm"] == Mode.HOLD
    stopped = rig.controller.q_c["left_arm"]
    assert np.all(np.abs(far - stopped)[[0, 2]] > 0.3), f"the stream stopped, yet the arm went on to {stopped}"
    assert np.abs(stopped - start).max() > 1e-3, "the arm never started"
    velocity = np.diff([c.v_des for c in rig.sent["left_arm"]], axis=0) / DT
    assert np.all(np.abs(velocity).max(axis=0) <= CONFIG.left_arm.array("acceleration") * 1.01 + 1e-6)
    assert any("braking" in text for text in rig.event_texts())
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0


def test_late_targets_of_a_braked_stream_are_refused_and_a_resumed_stream_is_taken():
    config = load_config(model=ROBOT, overrides={"safety": {"stream_timeout": 0.1}})
    rig = ready(config)
    start = rig.controller.q_c["left_arm"].copy()
    far = start + np.array([1.2, 0.0, 0.6, 0.0, 0.0, 0.0])
    clock = 5000.0  # s: the client's clock, far from ours (its stamps count only as differences)
    for k in range(5):  # a stamped stream at 50 Hz
        assert rig.command(joint_target(config, "left_arm", [], list(far), [], stamp=clock + 0.02 * k)).accepted
        rig.tick(4)
    rig.tick(math.ceil(config.safety.stream_timeout / DT) + 5)  # silent: braked
    assert any("braking" in text for text in rig.event_texts())
    # the stream's next two targets, published on time by the client, arrive now: late, refused
    for k in (5, 6):
        outcome = rig.command(joint_target(config, "left_arm", [], list(far), [], stamp=clock + 0.02 * k))
        assert not outcome.accepted and "arrived late" in outcome.message, outcome.message
    rig.tick(400)
    stopped = rig.controller.q_c["left_arm"]
    assert rig.controller.modes["left_arm"] == Mode.HOLD
    assert np.all(np.abs(far - stopped)[[0, 2]] > 0.3), f"a late target took the arm on to {stopped}"
    # the client resumes after a pause longer than stream_timeout: a one-shot target, approached to the end
    outcome = rig.command(joint_target(config, "left_arm", [], list(start), [], stamp=clock + 0.08 + 0.5))
    assert outcome.accepted, outcome.message
    rig.tick(1500)
    np.testing.assert_allclose(rig.controller.q_c["left_arm"], start, atol=1e-9)
    assert not rig.violations, rig.violations[:5]


def test_one_shot_targets_in_quick_succession_are_not_a_stream():
    rig = ready()
    start = np.array(CONFIG.ready_pose["left_arm"])
    for offset in (0.2, 0.4):  # two one-shot joint targets 0.1 s apart: the second replaces the first
        rig.queue(joints("left_arm", start + offset * np.eye(6)[0]))
        rig.tick(20)
    rig.tick(800)
    np.testing.assert_allclose(rig.controller.q_c["left_arm"], start + 0.4 * np.eye(6)[0], atol=1e-9)
    assert not any("braking" in text for text in rig.event_texts())


def test_another_controller_makes_us_yield_then_resume_from_the_measured_pose():
    rig = ready()
    rig.foreign = {"torso": ("/other_controller",)}
    rig.tick()
    assert rig.safe("torso") == SafeState.YIELDED
    count = len(rig.sent["torso"])
    rig.tick(10)
    assert len(rig.sent["torso"]) == count, "we published for a group another node commands"
    outcome = rig.command(joints("torso", CONFIG.ready_pose["torso"]))
    assert not outcome.accepted and "another node" in outcome.message
    rig.tick(math.ceil(2 * CONFIG.safety.foreign_command_quiet / DT))
    assert rig.safe("torso") == SafeState.YIELDED, "yielded for as long as the other node is on the graph"
    rig.foreign = {}
    rig.tick(math.ceil(CONFIG.safety.foreign_command_quiet / DT) + 1)
    assert rig.safe("torso") == SafeState.OK
    np.testing.assert_allclose(rig.sent["torso"][-1].p_des, rig.plant.joint_feedback("torso", 0).position,
                               atol=2e-3)
    assert not rig.violations, rig.violations[:5]


# --- property-based: random and adversarial command sequences --------------------------------------------

FRAMES = ("base_link", "torso_link4", "", "no_such_frame", "left_gripper_link")
INJECTED = {"fault", "silence", "foreign", "push"}  # what the driver, another node or a person does to the robot
finite = st.floats(-3.0, 3.0, allow_nan=False)
value = st.one_of(finite, st.sampled_from([math.nan, math.inf, -math.inf, 1e9, -1e9, 0.0]))
command = st.one_of(
    st.tuples(st.just("pose"), st.sampled_from(("left_arm", "right_arm")), st.sampled_from(FRAMES),
              st.lists(st.floats(-0.6, 0.9) | value, min_size=3, max_size=3),
              st.lists(value, min_size=4, max_size=4), st.floats(-2.0, 2.0)),
    st.tuples(st.just("joints"), st.sampled_from(MOTOR_GROUPS), st.lists(value, min_size=4, max_size=6),
              st.lists(st.floats(-1.0, 6.0) | value, max_size=6), st.floats(-2.0, 2.0)),
    st.tuples(st.just("free_drive"), st.sampled_from(("left_arm", "right_arm")), st.booleans()),
    st.tuples(st.just("twist"), st.lists(value, min_size=3, max_size=3)),
    st.tuples(st.just("stroke"), st.sampled_from(("left_gripper", "right_gripper")), value),
    st.tuples(st.just("estop"),),
    st.tuples(st.just("reset"),),
    st.tuples(st.just("fault"), st.sampled_from(("torso", "left_arm", "chassis", "left_gripper")),
              st.integers(0, 20)),
    st.tuples(st.just("silence"), st.sampled_from(("torso", "right_arm", "chassis")), st.booleans()),
    st.tuples(st.just("foreign"), st.sampled_from(("torso", "left_arm", "chassis")), st.booleans()),
    st.tuples(st.just("push"), st.sampled_from(("left_gripper_link", "right_arm_link4", "torso_link4")),
              st.lists(st.floats(-300.0, 300.0), min_size=3, max_size=3), st.floats(0.01, 0.5)),
    st.tuples(st.just("wait"), st.integers(1, 60)),
)


def apply(rig: Rig, step) -> None:
    kind, *args = step
    try:
        if kind == "pose":
            arm, frame, position, quaternion, age = args
            if age > 0.5:  # an old stamp
                check_age(rig.now - age, rig.now, CONFIG.cartesian.max_target_age, f"{arm} pose target")
            rig.queue(pose_request(ROBOT, arm, frame, np.array(position), np.array(quaternion)))
        elif kind == "joints":
            group, positions, velocities, _age = args
            rig.queue(joint_target(CONFIG, group, [], positions, velocities))
        elif kind == "free_drive":
            rig.queue(FreeDrive(args[0], args[1]))
        elif kind == "twist":
            rig.queue(BaseTwist(*args[0], "test"))
        elif kind == "stroke":
            rig.queue(StrokeTarget(args[0], args[1]))
        elif kind == "estop":
            rig.queue(EmergencyStop("property test"))
        elif kind == "reset":
            rig.queue(SafetyReset())
        elif kind == "fault":
            group, code = args
            rig.driver_errors[group] = {f"{group}_joint1": code} if code else {}
        elif kind == "silence":
            group, silent = args
            (rig.silent.add if silent else rig.silent.discard)(group)
        elif kind == "push":  # a person or an obstacle shoves a link (free-drive arms follow it)
            link, force, duration = args
            rig.plant.apply_wrench(link, np.array(force), np.zeros(3), duration)
        elif kind == "foreign":
            group, present = args
            rig.foreign = {**rig.foreign, group: ("/other",) if present else ()}
        else:
            rig.tick(args[0])
    except CommandError:
        pass  # refused before it reached the controller
    rig.tick()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(command, min_size=5, max_size=25))
@example([("free_drive", "left_arm", True), ("push", "left_gripper_link", [0.0, 300.0, 300.0], 0.5), ("wait", 60),
          ("estop",), ("twist", [math.nan, 1e9, 0.0]), ("reset",), ("wait", 60)])
@example([("joints", "left_arm", [0.3, 1.0, -1.0, 0.0, 0.2, 0.1], [], 0.0), ("pose", "right_arm", "base_link",
          [0.4, -0.3, 0.9], [0.0, 0.0, 0.0, 1.0], 0.0), ("twist", [1.5, 1e9, math.nan]), ("wait", 60),
          ("stroke", "left_gripper", 30.0), ("estop",), ("wait", 30), ("reset",), ("wait", 60)])
def test_every_output_satisfies_the_invariants_under_random_and_adversarial_commands(steps):
    rig = Rig()
    for step in steps:
        apply(rig, step)
    rig.tick(20)
    assert sum(len(sent) for sent in rig.sent.values()) > 0
    assert not rig.violations, rig.violations[:5]
    if not any(step[0] in INJECTED for step in steps):  # only commands, however bad: the controller keeps inside
        assert rig.core.guard.corrected == 0, [e for e in rig.event_texts() if "corrected" in e][:5]


def _random_command(rig: Rig, rng: np.random.Generator) -> Command:
    """A random valid command as ``bench/soak.py`` sends them (:func:`random_commands.draw`), for the rig."""
    kind, *args = random_commands.draw(rng, CONFIG)
    if kind == "joints":
        return joints(args[0], args[1])
    if kind == "hand":
        arm = f"{args[0]}_arm"
        position = rig.controller.ik.hand_pose(arm, "base_link")[:3, 3] + args[1]
        return pose_request(ROBOT, arm, "base_link", position, np.zeros(4))
    if kind == "twist":
        return BaseTwist(*args[0], "test")
    if kind == "stroke":
        return StrokeTarget(f"{args[0]}_gripper", args[1])
    return FreeDrive(f"{args[0]}_arm", args[1])


def test_random_valid_commands_over_jittered_ticks_need_no_correction_by_the_guard():
    """Valid commands every ~0.5 s, each tick 2.5, 5 or 7.5 ms after the one before (a loop's jitter): the
    controller's own commands stay inside every limit, so the output guard corrects nothing. (The IK once stepped
    by the nominal period whatever the real one, and went past v_max·period after a short tick.)"""
    rng = np.random.default_rng(0)
    rig = ready()
    for _ in range(80):
        rig.queue(_random_command(rig, rng))
        for _ in range(max(int(rng.exponential(0.5) / rig.period), 1)):
            rig.tick(period=float(rng.choice([0.0025, 0.005, 0.0075])))
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0, [e for e in rig.event_texts() if "corrected" in e][:5]


def test_the_ik_hands_over_states_whose_jerk_limited_continuation_keeps_the_speed_limit():
    """Fast hand targets (up to 0.25 m away per axis) drive joints to their speed limits. At every tick each IK
    joint's commanded velocity plus what ramping its commanded acceleration out at the jerk limit adds
    (``|v| + a²/(2·j_max)``, accelerating outwards) stays within v_max, so the joint move or stop that may start from
    that state needs no correction; joint targets sent in between are taken without one. (A soak found -5.0097 rad/s
    against 5 on a joint move started from the IK; before the fix this run had 22 ticks up to 7 % beyond.)"""
    rng = np.random.default_rng(1)
    rig = ready()
    controller = rig.controller
    beyond = []
    for _ in range(30):
        arm = str(rng.choice(ARMS))
        position = controller.ik.hand_pose(arm, "base_link")[:3, 3] + rng.uniform(-0.25, 0.25, 3)
        rig.queue(pose_request(ROBOT, arm, "base_link", position, np.zeros(4)))
        for _ in range(int(rng.uniform(20, 200))):
            rig.tick()
            for group in MOTOR_GROUPS:
                if controller.modes[group] != Mode.IK:
                    continue
                limits = CONFIG.group(group)
                v, a = controller.v_c[group], controller.a_c[group]
                settled = np.abs(v + a * np.abs(a) / (2.0 * limits.array("jerk"))) / limits.array("velocity")
                if settled.max() > 1.0:
                    beyond.append((group, float(settled.max())))
        if rng.random() < 0.3:
            rig.queue(joints(arm, CONFIG.ready_pose[arm]))
    assert not beyond, f"{len(beyond)} ticks beyond v_max, the worst {max(beyond, key=lambda b: b[1])}"
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0, [e for e in rig.event_texts() if "corrected" in e][:5]


def test_free_drive_off_to_an_arm_not_in_free_drive_keeps_its_commanded_path():
    """"Hold it where it is" sent to an arm that is not in free-drive: it holds (or stops along its jerk-limited
    stop) from the commanded state. Holding the measured pose instead made p_des jump wherever the arm was off its
    commanded path: in a soak, by the tracking lag of a motion; here, pushed off by 40 N at the gripper."""
    rig = ready()
    rig.plant.apply_wrench("left_gripper_link", np.array([0.0, 40.0, 0.0]), np.zeros(3), 1.0)
    rig.tick(60)
    limits = CONFIG.group("left_arm").array("velocity") * rig.period
    off = np.abs(rig.state.position("left_arm") - rig.controller.q_c["left_arm"]) / limits
    assert off.max() > 1.5, f"pushed off by only {off.max():.2f} v_max·period: the test shows nothing"
    assert rig.command(FreeDrive("left_arm", False)).accepted
    rig.tick(300)
    assert rig.controller.modes["left_arm"] == Mode.HOLD
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0, [e for e in rig.event_texts() if "corrected" in e][:5]


# --- what the driver says of its motors, and groups it does not publish -----------------------------------

def test_disabled_motors_are_followed_not_latched_and_nothing_jumps_when_enabled():
    rig = ready()
    rig.driver_errors["left_arm"] = {f"left_arm_joint{i}": 1 for i in range(1, 7)}  # "disabled"
    rig.disabled = {"left_arm"}  # the motors are off: the arm sinks under its own weight
    rig.tick()
    assert rig.safe("left_arm") == SafeState.DISABLED and rig.core.directives["left_arm"].action == Action.FOLLOW
    outcome = rig.command(joints("left_arm", CONFIG.ready_pose["left_arm"]))
    assert not outcome.accepted and "disabled" in outcome.message
    start = rig.plant.joint_feedback("left_arm", rig.now).position
    rig.tick(40)
    measured = rig.plant.joint_feedback("left_arm", rig.now).position
    assert np.abs(measured - start).max() > 0.05, "the unpowered arm did not move: the test shows nothing"
    np.testing.assert_allclose(rig.sent["left_arm"][-1].p_des, measured, atol=2e-2)
    rig.driver_errors["left_arm"], rig.disabled = {}, set()  # enabled: no reset needed, p_des where the arm is
    rig.tick()
    assert rig.safe("left_arm") == SafeState.OK and not rig.supervisor.groups["left_arm"].fault
    step = np.abs(rig.sent["left_arm"][-1].p_des - rig.sent["left_arm"][-2].p_des).max()
    assert step < 1e-2, f"p_des jumped {step:.3f} rad when the driver enabled the arm"
    assert rig.command(joints("left_arm", CONFIG.ready_pose["left_arm"])).accepted
    assert not rig.violations, rig.violations[:5]


def test_with_quiet_release_a_cleared_fault_goes_after_the_quiet_time():
    config = load_config(model=ROBOT, overrides={"safety": {"fault_release": "quiet", "fault_quiet_time": 0.5}})
    rig = ready(config)
    rig.driver_errors["right_arm"] = {"right_arm_joint2": 5}
    rig.tick()
    assert rig.safe("right_arm") == SafeState.DAMPED
    rig.driver_errors["right_arm"] = {}
    rig.tick(math.ceil(0.5 / DT) - 5)
    assert rig.safe("right_arm") == SafeState.DAMPED, "released before the quiet time"
    rig.tick(10)
    assert rig.safe("right_arm") == SafeState.OK
    assert any("released driver error" in text for text in rig.event_texts())


def test_a_group_the_driver_does_not_publish_is_missing_not_lost():
    """No chassis and no left gripper feedback from the start: torso and arms are commanded and keep running
    (the missing groups do not put the stack in a damped hold), the missing gripper refuses strokes."""
    rig = Rig(silent={"chassis", "left_gripper"})
    rig.tick(math.ceil(2 * CONFIG.safety.feedback_lost_timeout / DT))
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS), [rig.safe(g) for g in MOTOR_GROUPS]
    assert set(rig.state.missing()) == {"chassis", "left_gripper"}
    assert rig.command(joints("left_arm", np.add(CONFIG.ready_pose["left_arm"], 0.1))).accepted
    outcome = rig.command(StrokeTarget("left_gripper", 50.0))
    assert not outcome.accepted and "no feedback" in outcome.message
    assert rig.command(StrokeTarget("right_gripper", 50.0)).accepted
