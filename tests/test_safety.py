"""The safety supervisor in-process, in closed loop with the MuJoCo plant: guard, watchdogs, faults, e-stop, streams,
another controller; and a property-based test over random and adversarial command sequences (with shoves of the
robot, which drive free-drive arms beyond what the controller would command)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from r1_wbc.base.chassis import ChassisController
from r1_wbc.control.commands import CommandError, check_age, joint_target, pose_target
from r1_wbc.robot.config import load_config
from r1_wbc.control.controller import Mode, WholeBodyController
from r1_wbc.robot.model import MOTOR_GROUPS, RobotModel
from r1_wbc.safety.supervisor import (CHASSIS, ChassisBounds, GroupBounds, OutputGuard, SafeState, Supervisor,
                           chassis_violations, motor_violations)
from r1_wbc.sim.config import load_sim_config
from r1_wbc.sim.plant import R1Plant
from r1_wbc.control.state import ChassisCommand, MotorCommand, RobotState

ROBOT = RobotModel()
CONFIG = load_config(model=ROBOT)
DT = 1.0 / CONFIG.control_rate_hz
PHYSICS_STEPS = round(DT / load_sim_config().physics_step)


class Rig:
    """Controller, chassis and supervisor in closed loop with the plant, one control tick at a time.

    Feedback of the groups in :attr:`silent` is not delivered (a driver that stopped publishing). Every command
    the supervisor lets out is checked against the invariants and sent to the plant."""

    def __init__(self, config=CONFIG) -> None:
        self.plant = R1Plant(ROBOT, load_sim_config())
        self.state = RobotState(ROBOT)
        self.controller = WholeBodyController(ROBOT, config)
        self.chassis = ChassisController(config, DT)
        self.supervisor = Supervisor(self.controller, self.chassis, config)
        self.bounds = {g: GroupBounds.from_config(config, g) for g in MOTOR_GROUPS}
        self.chassis_bounds = ChassisBounds.from_config(config)
        self.now = 100.0
        self.silent: set[str] = set()
        self.sent: dict[str, list[MotorCommand]] = {g: [] for g in MOTOR_GROUPS}
        self.violations: list[str] = []
        self._steering: np.ndarray | None = None
        self.feed()
        self.state.assemble()
        self.supervisor.start(self.state, self.now)

    def feed(self) -> None:
        for group in MOTOR_GROUPS:
            if group not in self.silent:
                self.state.update_joints(group, self.plant.joint_feedback(group, self.now))
                self.supervisor.feedback(group, self.now, self.now)
        for gripper in ("left_gripper", "right_gripper"):
            self.state.update_stroke(gripper, self.plant.stroke_mm[gripper])
        if CHASSIS not in self.silent:
            self.state.update_chassis(self.plant.chassis_feedback(self.now))
            self.supervisor.feedback(CHASSIS, self.now, self.now)

    def tick(self, count: int = 1) -> None:
        for _ in range(count):
            self.feed()
            self.state.assemble()
            output = self.supervisor.step(self.state, self.now)
            for group, command in output.commands.items():
                if command is None:
                    continue
                previous = self.sent[group][-1].p_des if self.sent[group] else None
                self.violations += motor_violations(self.bounds[group], command, previous)
                self.sent[group].append(command)
                self.plant.set_motor_command(group, command)
            if output.chassis is not None:
                self.violations += chassis_violations(self.chassis_bounds, output.chassis, self._steering)
                self.plant.set_chassis_command(output.chassis)
            self._steering = None if output.chassis is None else output.chassis.steering
            for gripper, stroke in output.strokes_mm.items():
                self.plant.set_stroke_target(gripper, stroke)
            self.plant.step(PHYSICS_STEPS)
            self.now += DT

    def hand_z(self, arm: str = "left_arm") -> float:
        return float(self.plant.body_pose(f"{arm.split('_')[0]}_gripper_link")[0][2])

    def safe(self, group: str) -> SafeState:
        return self.supervisor.groups[group].state


def ready(config=CONFIG) -> Rig:
    rig = Rig(config)
    rig.tick(20)
    return rig


# --- the output guard -------------------------------------------------------------------------------------

def _hold_command(group: str, pose: np.ndarray) -> MotorCommand:
    n = len(pose)
    section = CONFIG.group(group)
    return MotorCommand(pose.copy(), np.zeros(n), section.array("kp"), section.array("kd"), np.zeros(n))


def test_guard_corrects_every_invariant_and_reports_each_episode_once():
    guard = OutputGuard(CONFIG)
    pose = np.array(CONFIG.ready_pose["left_arm"])
    guard.reset("left_arm", pose)
    bad = _hold_command("left_arm", pose)
    bad.p_des[0] = math.nan
    bad.p_des[1] = 50.0
    bad.v_des[2] = -1e9
    bad.kp[3] = 1e6
    bad.kd[4] = -1.0
    bad.t_ff[5] = math.inf
    bounds = GroupBounds.from_config(CONFIG, "left_arm")
    assert motor_violations(bounds, bad, pose)
    previous = pose
    for tick in range(3):
        sent = guard.motor("left_arm", bad)
        guard.end_tick()
        assert not motor_violations(bounds, sent, previous), tick
        previous = sent.p_des
    assert sent.p_des[0] == pose[0], "a NaN p_des must hold the last value sent"
    assert sent.p_des[1] == pytest.approx(pose[1] + 3 * bounds.max_step[1]), "p_des must ramp at v_max·dt"
    assert sent.v_des[2] == -bounds.velocity[2] and sent.kp[3] == bounds.kp[3] and sent.kd[4] == 0.0
    assert sent.t_ff[5] == 0.0
    # One report per violation for the whole episode, each naming the joint, the value and the limit.
    assert len(guard.reports) == 7, guard.reports
    assert any(r.startswith("left_arm_joint2: p_des 50 outside joint limits") for r in guard.reports)
    assert any("left_arm_joint2: p_des step" in r for r in guard.reports)
    assert any(r.startswith("left_arm_joint4: kp 1e+06 outside configured kp") and "200" not in r
               for r in guard.reports)
    # A clean tick ends the episodes; the same violation later is a new episode, reported again.
    guard.motor("left_arm", _hold_command("left_arm", sent.p_des))
    guard.end_tick()
    guard.motor("left_arm", bad)
    guard.end_tick()
    assert len(guard.reports) == 14


def test_guard_keeps_chassis_angles_in_range_and_wheels_under_the_maximum():
    guard = OutputGuard(CONFIG)
    bounds = ChassisBounds.from_config(CONFIG)
    first = guard.chassis(ChassisCommand(np.array([3.0, -3.0, math.nan]), np.array([9.0, math.nan, -9.0])),
                          np.zeros(3))
    assert not chassis_violations(bounds, first, np.zeros(3))
    np.testing.assert_allclose(first.wheel_speed, [2.0, 0.0, -2.0])
    assert np.all(np.abs(first.steering) <= bounds.max_step + 1e-12)
    assert any("steer_fl: steering 3 outside steering range" in r for r in guard.reports)
    assert guard.chassis(None, np.zeros(3)) is None


def test_a_stroke_outside_the_range_or_too_fast_is_limited():
    guard = OutputGuard(CONFIG)
    assert guard.stroke("left_gripper", 150.0) == 100.0
    assert guard.stroke("left_gripper", math.nan) == 100.0
    assert guard.stroke("left_gripper", 0.0) == pytest.approx(100.0 - CONFIG.gripper.stroke_rate_mm_s * DT)


# --- watchdogs --------------------------------------------------------------------------------------------

def test_stale_feedback_holds_then_damps_and_resumes_without_a_jump():
    rig = ready()
    rig.controller.set_joint_target(joint_target(CONFIG, "left_arm", [], list(np.add(
        CONFIG.ready_pose["left_arm"], [0.3, 0.0, 0.2, 0.0, 0.0, 0.0])), []))
    rig.tick(40)
    z = rig.hand_z()
    rig.silent = {"left_arm"}
    stale_ticks = math.ceil(CONFIG.safety.feedback_timeout / DT) + 1
    rig.tick(stale_ticks)
    assert rig.safe("left_arm") == SafeState.HOLD and "left_arm" in rig.controller.frozen
    held = rig.sent["left_arm"][-1].p_des
    rig.tick(2)
    np.testing.assert_array_equal(rig.sent["left_arm"][-1].p_des, held)
    assert not np.any(rig.sent["left_arm"][-1].v_des)
    rig.tick(math.ceil(CONFIG.safety.feedback_lost_timeout / DT))
    assert all(rig.safe(g) == SafeState.DAMPED for g in MOTOR_GROUPS), rig.supervisor.report(rig.now)
    assert rig.chassis.locked is not None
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
    assert z - rig.hand_z() < 0.01, f"the hand dropped {(z - rig.hand_z()) * 1e3:.1f} mm"
    assert not rig.controller.locked


def test_a_short_feedback_gap_pauses_a_joint_move_which_then_reaches_its_target():
    """Also a target sent during the pause is kept and started when feedback returns."""
    rig = ready()
    target = np.add(CONFIG.ready_pose["left_arm"], [0.3, 0.0, 0.2, 0.0, 0.0, 0.0])
    rig.controller.set_joint_target(joint_target(CONFIG, "left_arm", [], list(target), []))
    rig.tick(40)
    rig.silent = {"left_arm"}
    rig.tick(math.ceil(CONFIG.safety.feedback_timeout / DT) + 10)
    assert rig.safe("left_arm") == SafeState.HOLD
    held = rig.sent["left_arm"][-1].p_des.copy()
    target = target + np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])  # a new target while paused: kept, started later
    rig.controller.set_joint_target(joint_target(CONFIG, "left_arm", [], list(target), []))
    rig.tick(5)
    np.testing.assert_array_equal(rig.sent["left_arm"][-1].p_des, held)
    rig.silent = set()
    rig.tick(600)
    assert rig.safe("left_arm") == SafeState.OK and rig.controller.modes["left_arm"] == Mode.HOLD
    np.testing.assert_allclose(rig.controller.q_c["left_arm"], target, atol=1e-9)
    assert not rig.violations, rig.violations[:5]


def test_a_stall_of_the_loop_itself_is_not_taken_for_lost_feedback():
    rig = ready()
    rig.now += 0.3  # the process stalled: no tick and no feedback for 300 ms; feedback arrives with the next tick
    rig.tick(5)
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS)


def test_late_feedback_counts_as_stale():
    rig = ready()
    for _ in range(math.ceil(CONFIG.safety.feedback_timeout / DT) + 2):
        rig.supervisor.feedback("torso", rig.now, rig.now - 0.5)  # arrives 500 ms after its stamp
        rig.silent = {"torso"}
        rig.tick()
    assert rig.safe("torso") == SafeState.HOLD
    assert "torso feedback 0.500 s late" in rig.supervisor.report(rig.now)["torso.reason"]


def test_a_driver_error_damps_the_group_refuses_targets_and_resets_once_cleared():
    rig = ready()
    z = rig.hand_z("right_arm")
    rig.supervisor.driver_status("right_arm", {"right_arm_joint2": 5})
    rig.tick()
    assert rig.safe("right_arm") == SafeState.DAMPED and rig.safe("left_arm") == SafeState.OK
    with pytest.raises(CommandError, match=r"driver error 5 \(excessive torque\) on right_arm_joint2"):
        rig.controller.set_joint_target(joint_target(CONFIG, "right_arm", [], CONFIG.ready_pose["right_arm"], []))
    released, message = rig.supervisor.reset()
    assert not released and "still reports 5 (excessive torque)" in message
    rig.supervisor.driver_status("right_arm", {})
    rig.tick(10)
    assert rig.safe("right_arm") == SafeState.DAMPED, "a driver fault stays latched until reset"
    assert rig.supervisor.reset()[0]
    rig.tick(300)
    assert rig.safe("right_arm") == SafeState.OK and "right_arm" not in rig.controller.locked
    assert abs(z - rig.hand_z("right_arm")) < 0.01
    assert not rig.violations, rig.violations[:5]


def test_emergency_stop_ramps_the_base_down_damps_the_arms_and_latches():
    rig = ready()
    rig.chassis.set_acceleration_limits(0.2, 0.2, 0.2)  # a user's gentle limits do not slow the e-stop
    rig.chassis.command_twist(0.8, 0.0, 0.0, rig.now)
    for _ in range(300):
        rig.chassis.command_twist(0.8, 0.0, 0.0, rig.now)
        rig.tick()
    moving = rig.chassis.commanded_twist[0]
    z = rig.hand_z()
    rig.supervisor.engage_estop("test")
    # From 0.8 m/s at 2.5 m/s² (jerk-limited at 10 m/s³): at rest within 0.32 + 0.25 s; allow a margin.
    rig.tick(round(0.8 / DT))
    assert moving > 0.1 and abs(rig.chassis.commanded_twist[0]) < 1e-6
    assert all(rig.safe(g) == SafeState.DAMPED for g in MOTOR_GROUPS)
    with pytest.raises(CommandError, match="emergency stop"):
        rig.chassis.command_twist(0.5, 0.0, 0.0, rig.now)
    with pytest.raises(CommandError, match="emergency stop"):
        rig.controller.set_free_drive("left_arm", True, rig.state)
    rig.tick(400)
    assert rig.safe("left_arm") == SafeState.DAMPED, "the e-stop must stay latched"
    assert z - rig.hand_z() < 0.01
    assert rig.supervisor.reset()[0]
    rig.tick(5)
    assert all(rig.safe(g) == SafeState.OK for g in MOTOR_GROUPS)
    rig.chassis.command_twist(0.2, 0.0, 0.0, rig.now)
    assert not rig.violations, rig.violations[:5]


def test_a_stopped_target_stream_brakes_instead_of_going_on():
    config = load_config(model=ROBOT, overrides={"safety": {"stream_timeout": 0.1}})
    rig = ready(config)
    start = rig.controller.q_c["left_arm"].copy()
    far = start + np.array([1.2, 0.0, 0.6, 0.0, 0.0, 0.0])
    for _ in range(5):  # a stream at 50 Hz of a target that leads far ahead
        rig.controller.set_joint_target(joint_target(config, "left_arm", [], list(far), []))
        rig.supervisor.target_accepted("left_arm", "joints", rig.now)
        rig.tick(4)
    rig.tick(math.ceil(config.safety.stream_timeout / DT) + 400)
    assert rig.controller.modes["left_arm"] == Mode.HOLD
    stopped = rig.controller.q_c["left_arm"]
    assert np.all(np.abs(far - stopped)[[0, 2]] > 0.3), f"the stream stopped, yet the arm went on to {stopped}"
    assert np.abs(stopped - start).max() > 1e-3, "the arm never started"
    velocity = np.diff([c.v_des for c in rig.sent["left_arm"]], axis=0) / DT
    assert np.all(np.abs(velocity).max(axis=0) <= CONFIG.left_arm.array("acceleration") * 1.01 + 1e-6)
    assert not rig.violations, rig.violations[:5]


def test_one_shot_targets_in_quick_succession_are_not_a_stream():
    rig = ready()
    start = np.array(CONFIG.ready_pose["left_arm"])
    for offset in (0.2, 0.4):  # two one-shot joint targets 0.1 s apart: the second replaces the first
        rig.controller.set_joint_target(joint_target(CONFIG, "left_arm", [], list(start + offset * np.eye(6)[0]), []))
        rig.supervisor.target_accepted("left_arm", "joints", rig.now)
        rig.tick(20)
    rig.tick(800)
    np.testing.assert_allclose(rig.controller.q_c["left_arm"], start + 0.4 * np.eye(6)[0], atol=1e-9)
    assert not any("braking" in event for event in rig.supervisor.events)


def test_another_controller_makes_us_yield_then_resume_from_the_measured_pose():
    rig = ready()
    rig.supervisor.foreign_command("torso", rig.now)
    rig.tick()
    assert rig.safe("torso") == SafeState.YIELDED
    count = len(rig.sent["torso"])
    rig.tick(10)
    assert len(rig.sent["torso"]) == count, "we published for a group another node commands"
    rig.tick(math.ceil(CONFIG.safety.foreign_command_quiet / DT))
    assert rig.safe("torso") == SafeState.OK
    np.testing.assert_allclose(rig.sent["torso"][-1].p_des, rig.plant.joint_feedback("torso", 0).position,
                               atol=2e-3)


# --- property-based: random and adversarial command sequences --------------------------------------------

FRAMES = ("base_link", "torso_link4", "", "no_such_frame", "left_gripper_link")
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
    st.tuples(st.just("foreign"), st.sampled_from(("torso", "left_arm", "chassis"))),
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
            rig.controller.set_hand_target(pose_target(ROBOT, rig.state.q, arm, frame, np.array(position),
                                                       np.array(quaternion)))
            rig.supervisor.target_accepted(arm, "pose", rig.now)
        elif kind == "joints":
            group, positions, velocities, _age = args
            rig.controller.set_joint_target(joint_target(CONFIG, group, [], positions, velocities))
            rig.supervisor.target_accepted(group, "joints", rig.now)
        elif kind == "free_drive":
            rig.controller.set_free_drive(args[0], args[1], rig.state)
        elif kind == "twist":
            rig.chassis.command_twist(*args[0], rig.now)
        elif kind == "stroke":
            rig.controller.set_stroke_target(args[0], args[1])
        elif kind == "estop":
            rig.supervisor.engage_estop("property test")
        elif kind == "reset":
            rig.supervisor.reset()
        elif kind == "fault":
            group, code = args
            rig.supervisor.driver_status(group, {f"{group}_joint1": code} if code else {})
        elif kind == "silence":
            group, silent = args
            (rig.silent.add if silent else rig.silent.discard)(group)
        elif kind == "push":  # a person or an obstacle shoves a link (free-drive arms follow it)
            link, force, duration = args
            rig.plant.apply_wrench(link, np.array(force), np.zeros(3), duration)
        elif kind == "foreign":
            rig.supervisor.foreign_command(args[0], rig.now)
        else:
            rig.tick(args[0])
    except CommandError:
        pass  # rejected: must change nothing the invariants see
    rig.tick()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(command, min_size=5, max_size=25))
@example([("free_drive", "left_arm", True), ("push", "left_gripper_link", [0.0, 300.0, 300.0], 0.5), ("wait", 60),
          ("estop",), ("twist", [math.nan, 1e9, 0.0]), ("reset",), ("wait", 60)])
def test_every_output_satisfies_the_invariants_under_random_and_adversarial_commands(steps):
    rig = Rig()
    for step in steps:
        apply(rig, step)
    rig.tick(20)
    assert sum(len(sent) for sent in rig.sent.values()) > 0
    assert not rig.violations, rig.violations[:5]
