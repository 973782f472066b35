"""Planned moves in the deterministic rig: the goal solver's configuration for a hand target the live IK stalls
before, reached by one synchronised jerk-limited move of torso and arm, measured on the simulated plant; refusals
that change nothing; a stream that takes over mid-move; and the routing of one-shot targets and streams
(:mod:`r1_wbc.planning.one_shot`)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from rig import CONFIG, ROBOT, Rig

from r1_wbc.control.commands import FreeDrive, PlannedMove, PoseTarget, joint_target, pose_request
from r1_wbc.control.controller import Mode
from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.planning.goal import GoalSolver, HandTarget
from r1_wbc.planning.one_shot import OneShotTargets, Route
from r1_wbc.planning.sampling import HoldableSampler, ready_configuration
from r1_wbc.robot.config import PlanningConfig
from r1_wbc.robot.model import GRIPPER_FRAMES, GROUP_JOINTS, matrix_quaternion
from r1_wbc.safety.supervisor import SafeState

DT = 1.0 / CONFIG.control_rate_hz


@pytest.fixture(scope="module")
def solver() -> GoalSolver:
    return GoalSolver(ROBOT, CONFIG, time_budget=60.0)  # the starts decide, not the machine's load


def behind_target() -> pin.SE3:
    """The left hand's pose (base_link) in a holdable configuration with the hand 25 cm behind its ready place."""
    start = ready_configuration(ROBOT, CONFIG)
    ready_x = ROBOT.frame_pose(start, GRIPPER_FRAMES["left_arm"]).translation[0]
    sampler = HoldableSampler(ROBOT, CONFIG, SelfCollisions(ROBOT, [("left_gripper_link", "base_link")]))
    q = sampler.draw(np.random.default_rng(11), start,
                     lambda q: ROBOT.frame_pose(q, GRIPPER_FRAMES["left_arm"]).translation[0] < ready_x - 0.25)
    return ROBOT.frame_pose(q, GRIPPER_FRAMES["left_arm"])


def planned_move(rig: Rig, solver: GoalSolver, pose: pin.SE3) -> PlannedMove:
    """The planner's move for the left hand to ``pose`` from the rig's commanded configuration, the right arm kept."""
    goal = solver.solve(rig.controller.commanded_configuration(), [HandTarget("left_arm", pose.translation,
                                                                              pose.rotation)], ("right_arm",))
    assert goal.reached, goal.message
    target = PoseTarget("left_arm", pose.homogeneous.copy(), False)
    return PlannedMove({g: ROBOT.get_group(goal.q, g) for g in ("torso", "left_arm")}, (target,), "test")


def plant_hand_error(rig: Rig, pose: pin.SE3) -> tuple[float, float]:
    """Position (m) and orientation (rad) error of the plant's left gripper link against ``pose``."""
    position, rotation = rig.plant.body_pose("left_gripper_link")
    return (float(np.linalg.norm(position - pose.translation)),
            float(np.linalg.norm(pin.log3(pose.rotation.T @ rotation))))


def test_the_live_ik_alone_stalls_before_the_target_behind():
    """The premise: the live IK, from ready, stalls short of the target 25 cm behind (it ended beyond 0.1 m at the
    torso's torque limit while only the guard knew the loads; with its static-load rows the IK gets within 25 mm
    and stops there, torso_joint2 and left_arm_joint2 at their shares)."""
    rig = Rig()
    rig.tick(20)
    pose = behind_target()
    outcome = rig.command(pose_request(ROBOT, "left_arm", "base_link", pose.translation,
                                       np.array(matrix_quaternion(pose.rotation))))
    assert outcome.accepted, outcome.message
    rig.tick(round(4.0 / DT))
    assert plant_hand_error(rig, pose)[0] > 0.01


def test_a_planned_move_reaches_the_target_behind_with_torso_and_arm_together(solver):
    rig = Rig()
    rig.tick(20)
    pose = behind_target()
    right_before = rig.state.position("right_arm").copy()
    outcome = rig.command(planned_move(rig, solver, pose))
    assert outcome.accepted, outcome.message
    assert rig.controller.modes["torso"] == rig.controller.modes["left_arm"] == Mode.JOINT_MOVE
    finished = {}
    for tick in range(round(6.0 / DT)):
        rig.tick()
        for group in ("torso", "left_arm"):
            if group not in finished and rig.controller.modes[group] == Mode.HOLD:
                finished[group] = tick
    assert set(finished) == {"torso", "left_arm"}
    assert abs(finished["torso"] - finished["left_arm"]) <= 1  # synchronised: they arrive together
    position_error, orientation_error = plant_hand_error(rig, pose)
    assert position_error < 0.003 and orientation_error < np.radians(1.5), (position_error, orientation_error)
    assert rig.controller.hand_targets["left_arm"] is not None  # held as the hand's target
    assert rig.controller.modes["right_arm"] == Mode.HOLD  # kept where it was (its joints; the torso carried it)
    assert np.abs(rig.state.position("right_arm") - right_before).max() < 0.01
    assert "planned move arrived" in " ".join(rig.event_texts())
    assert not rig.violations, rig.violations[:5]


def test_a_hand_target_after_a_planned_move_is_tracked_from_there_without_swinging_the_body(solver):
    """At the planned goal (its centre of mass far from the ready pose's) a target 1 cm up: the IK starts there
    and keeps the centre of mass where it is. Pulling it to the ready pose's instead swung the torso at 1.5 rad/s
    and the arms at 3.3 rad/s, and the hand ended 15 mm off."""
    rig = Rig()
    rig.tick(20)
    pose = behind_target()
    assert rig.command(planned_move(rig, solver, pose)).accepted
    rig.tick(round(2.0 / DT))
    assert all(mode == Mode.HOLD for mode in rig.controller.modes.values())
    sent_before = len(rig.sent["torso"])
    up = pin.SE3(pose.rotation, pose.translation + np.array([0.0, 0.0, 0.01]))
    assert rig.command(pose_request(ROBOT, "left_arm", "base_link", up.translation,
                                    np.array(matrix_quaternion(up.rotation)))).accepted
    rig.tick(round(1.5 / DT))
    torso_speed = max(np.abs(c.v_des).max() for c in rig.sent["torso"][sent_before:])
    assert torso_speed < 0.1, torso_speed
    assert plant_hand_error(rig, up)[0] < 0.002
    assert not rig.violations, rig.violations[:5]


def test_a_planned_move_outside_the_ranges_or_in_free_drive_is_refused_and_nothing_changes(solver):
    rig = Rig()
    rig.tick(20)
    move = planned_move(rig, solver, behind_target())
    commanded = {g: rig.controller.q_c[g].copy() for g in ("torso", "left_arm", "right_arm")}
    outside = dict(move.positions)
    outside["left_arm"] = outside["left_arm"] + np.array([0, 0, 0, 0, 3.0, 0])  # J5 beyond 1.658 rad
    outcome = rig.command(PlannedMove(outside, move.targets))
    assert not outcome.accepted and "left_arm goal" in outcome.message and "operational range" in outcome.message
    assert rig.command(FreeDrive("left_arm", True)).accepted
    outcome = rig.command(move)
    assert not outcome.accepted and "left_arm is in free-drive" in outcome.message
    assert rig.controller.modes["torso"] == Mode.HOLD
    assert np.array_equal(rig.controller.q_c["torso"], commanded["torso"])


def test_a_planned_move_whose_joint_path_passes_through_the_body_is_refused():
    """A goal (arm joints only) whose straight joint path from ready sweeps the left hand through the torso: the
    midpoint of the path, checked here with coal, is in contact; the move is refused and nothing moves."""
    rig = Rig()
    rig.tick(20)
    pairs = SelfCollisions(ROBOT, rig.controller.ik.collision_pairs)
    start = rig.controller.q_c["left_arm"].copy()
    section = CONFIG.group("left_arm")
    rng = np.random.default_rng(3)
    for _ in range(2000):
        goal = rng.uniform(section.array("position_lower"), section.array("position_upper"))
        q_goal, q_mid = rig.controller.commanded_configuration(), rig.controller.commanded_configuration()
        ROBOT.set_group(q_goal, "left_arm", goal)
        ROBOT.set_group(q_mid, "left_arm", 0.5 * (start + goal))
        if pairs.closest(q_goal)[0] > 0.02 and pairs.closest(q_mid)[0] < -0.02:
            break
    else:
        pytest.fail("no goal with a path through contact found")
    outcome = rig.command(PlannedMove({"left_arm": goal}, ()))
    assert not outcome.accepted and "planned move refused" in outcome.message, outcome.message
    assert rig.controller.modes["left_arm"] == Mode.HOLD and np.array_equal(rig.controller.q_c["left_arm"], start)


def test_a_stream_during_a_planned_move_takes_over_without_a_jump(solver):
    """A 50 Hz stream for the moving hand: the planned move (torso and arm) arrives first (stopped mid-way, each
    group along its own stop, the torso ran on far enough to take the hand 32 cm off the path, where the IK then
    stalled at a torque limit), then the IK tracks the stream; v_des changes by no more than the acceleration limit
    allows per tick up to the IK's entry, and the hand ends where the controller's target ends."""
    rig = Rig()
    rig.tick(20)
    assert rig.command(planned_move(rig, solver, behind_target())).accepted
    rig.tick(round(0.5 / DT))  # mid-move, at speed
    assert np.abs(rig.controller.v_c["left_arm"]).max() > 0.3
    hand = ROBOT.frame_pose(rig.controller.commanded_configuration(), GRIPPER_FRAMES["left_arm"])
    sent_before = {g: len(rig.sent[g]) for g in ("torso", "left_arm")}
    modes, entered = [], None
    for k in range(60):  # from where the hand is commanded, 1 mm up a message
        rig.queue(pose_request(ROBOT, "left_arm", "base_link", hand.translation + [0.0, 0.0, 0.001 * k],
                               np.array(matrix_quaternion(hand.rotation))))
        for _ in range(4):
            rig.tick()
            modes.append(rig.controller.modes["left_arm"])
            if entered is None and modes[-1] == Mode.IK:
                entered = {g: len(rig.sent[g]) for g in ("torso", "left_arm")}
    assert modes[0] == Mode.JOINT_MOVE and modes[-1] == Mode.IK, modes
    assert not rig.controller.planned_targets  # the planned move's targets are not taken up
    # v_des within the acceleration limit per tick up to the IK's entry (the IK's own steps are not acceleration-
    # limited: issue 14's open part, the strict xfails of tests/test_stops.py); p_des continuous throughout (the rig)
    for group in ("torso", "left_arm"):
        v_des = np.array([c.v_des for c in rig.sent[group][sent_before[group] - 5:entered[group] - 1]])
        change = np.abs(np.diff(v_des, axis=0)).max(axis=0)
        limit = CONFIG.group(group).array("acceleration") * DT
        assert np.all(change <= limit * 1.05 + 1e-9), (group, change, limit)
    assert not rig.violations, rig.violations[:5]
    assert any("planned move arrived" in text for text in rig.event_texts())
    rig.tick(round(3.0 / DT))  # the stream is silent now: its smoothed target braked to rest, the hand on it
    target = rig.controller.hand_targets["left_arm"]
    assert target is not None and plant_hand_error(rig, pin.SE3(target.pose))[0] < 0.005
    assert not rig.violations, rig.violations[:5]


def test_a_hand_target_during_a_joint_move_waits_for_its_stop():
    """A pose target 0.4 s into a joint move of the left arm: the move ends along its jerk-limited stop (v_des within
    the acceleration limit per tick, where entering the IK at speed jumped it by 0.4 rad/s), then the IK takes the
    target from rest and the hand reaches it."""
    rig = Rig()
    rig.tick(20)
    goal = rig.controller.q_c["left_arm"] + np.array([0.6, -0.3, -0.4, 0.5, 0.4, 0.3])
    assert rig.command(joint_target(CONFIG, "left_arm", list(GROUP_JOINTS["left_arm"]), list(goal), [])).accepted
    rig.tick(round(0.4 / DT))
    assert np.abs(rig.controller.v_c["left_arm"]).max() > 0.3
    hand = ROBOT.frame_pose(rig.controller.commanded_configuration(), GRIPPER_FRAMES["left_arm"])
    sent_before = len(rig.sent["left_arm"])
    outcome = rig.command(pose_request(ROBOT, "left_arm", "base_link", hand.translation,
                                       np.array(matrix_quaternion(hand.rotation))))
    assert outcome.accepted and "once its joint move has stopped" in outcome.message
    entered = None
    for _ in range(round(2.0 / DT)):
        rig.tick()
        if entered is None and rig.controller.modes["left_arm"] == Mode.IK:
            entered = len(rig.sent["left_arm"])
    assert entered is not None
    v_des = np.array([c.v_des for c in rig.sent["left_arm"][sent_before - 5:entered]])
    change = np.abs(np.diff(v_des, axis=0)).max(axis=0)
    assert np.all(change <= CONFIG.group("left_arm").array("acceleration") * DT * 1.05 + 1e-9), change
    rig.tick(round(2.0 / DT))
    assert plant_hand_error(rig, hand)[0] < 0.003
    assert not rig.violations, rig.violations[:5]


def test_a_new_plan_during_a_planned_move_starts_from_the_moving_state(solver):
    """A second planned move (back to the ready hand, 5 cm off) 0.5 s into the first: it starts where the first one
    is, at its speed (v_des within the acceleration limit per tick), and the hand arrives at the second target."""
    rig = Rig()
    rig.tick(20)
    ready_hand = ROBOT.frame_pose(rig.controller.commanded_configuration(), GRIPPER_FRAMES["left_arm"])
    assert rig.command(planned_move(rig, solver, behind_target())).accepted
    rig.tick(round(0.5 / DT))
    assert np.abs(rig.controller.v_c["left_arm"]).max() > 0.3
    sent_before = {g: len(rig.sent[g]) for g in ("torso", "left_arm")}
    second = pin.SE3(ready_hand.rotation, ready_hand.translation + np.array([0.05, 0.0, -0.05]))
    outcome = rig.command(planned_move(rig, solver, second))
    assert outcome.accepted, outcome.message
    rig.tick(round(4.0 / DT))
    assert rig.controller.modes["left_arm"] == Mode.HOLD
    position_error, orientation_error = plant_hand_error(rig, second)
    assert position_error < 0.003 and orientation_error < np.radians(1.5), (position_error, orientation_error)
    for group in ("torso", "left_arm"):
        v_des = np.array([c.v_des for c in rig.sent[group][sent_before[group] - 5:]])
        change = np.abs(np.diff(v_des, axis=0)).max(axis=0)
        limit = CONFIG.group(group).array("acceleration") * DT
        assert np.all(change <= limit * 1.05 + 1e-9), (group, change, limit)
    assert not rig.violations, rig.violations[:5]


def request(pose_z: float, arm: str = "left_arm"):
    return pose_request(ROBOT, arm, "base_link", np.array([0.4, 0.2, pose_z]), np.array([0.0, 0.0, 0.0, 1.0]))


def test_one_shot_targets_are_planned_and_streams_go_to_the_live_ik():
    routes = OneShotTargets(PlanningConfig(stream_window=0.5, timeout=5.0))
    first = request(1.0)
    assert routes.route(first, 10.0, moving=False, holding=False) == Route.PLAN
    routes.asked(first, "call-1", 10.0)
    assert routes.route(request(1.0), 10.1, moving=False, holding=False) == Route.DROP  # repeated while planned
    assert routes.answered("left_arm", "call-1", reached=True) is not None
    assert routes.route(request(1.0), 11.0, moving=True, holding=False) == Route.DROP  # while it moves
    assert routes.route(request(1.0), 13.0, moving=False, holding=True) == Route.DROP  # arrived and held
    assert routes.route(request(1.0), 15.0, moving=False, holding=False) == Route.PLAN  # sent elsewhere since
    # a stream: the first target is planned, the second (10 Hz later, 1 mm on) abandons the plan
    routes = OneShotTargets(PlanningConfig(stream_window=0.5))
    assert routes.route(request(1.0), 20.0, False, False) == Route.PLAN
    routes.asked(request(1.0), "call-2", 20.0)
    assert routes.route(request(1.001), 20.1, False, False) == Route.STREAM
    assert routes.answered("left_arm", "call-2", reached=True) is None  # stale: the stream took over
    assert routes.route(request(1.001), 20.2, False, False) == Route.STREAM  # a stream resting on its last pose
    assert routes.route(request(1.3), 25.0, False, False) == Route.PLAN  # after a pause: one-shot again
    # an arm's targets do not decide for the other arm
    assert routes.route(request(1.0, "right_arm"), 25.1, False, False) == Route.PLAN


def test_an_unreachable_answer_drops_its_repeats_and_an_unanswered_question_expires():
    routes = OneShotTargets(PlanningConfig(stream_window=0.5, timeout=2.0))
    routes.asked(request(1.0), "call-3", 10.0)
    assert routes.answered("left_arm", "call-3", reached=False) is not None
    assert routes.route(request(1.0), 12.0, False, False) == Route.PLAN  # (its first arrival was never routed)
    routes.asked(request(1.0), "call-4", 12.0)
    routes.answered("left_arm", "call-4", reached=False)
    assert routes.route(request(1.0), 14.0, False, False) == Route.DROP  # refused: re-sending it changes nothing
    routes.asked(request(1.2, "right_arm"), "call-5", 20.0)
    assert routes.expired(21.9) == []
    expired = routes.expired(22.0)
    assert [q.handle for q in expired] == ["call-5"] and "right_arm" not in routes.pending


# A two-handed planned move through one via: bench/plan.py's target 2 (seed 0) as the planner routed it (its straight
# path loads right_arm_joint2 to 91 % of its limit), rounded to 0.1 mrad.
ROUTED_VIA = {"torso": [0.3518, -1.1793, -1.1601, -1.1939],
              "left_arm": [0.8441, 2.3637, -2.0682, 0.3258, 0.6262, 0.0076],
              "right_arm": [-1.0656, 1.9169, -2.3856, 0.1698, 0.4935, -0.1086]}
ROUTED_GOAL = {"torso": [0.106, -0.7034, -1.372, -2.3625],
               "left_arm": [0.1283, 1.7873, -1.5964, 0.6517, 1.2524, 0.0153],
               "right_arm": [-0.6955, 0.8063, -2.2989, 0.3497, 0.9793, -0.2159]}


def routed_move() -> PlannedMove:
    return PlannedMove({g: np.array(v) for g, v in ROUTED_GOAL.items()}, (), "test",
                       ({g: np.array(v) for g, v in ROUTED_VIA.items()},))


def commanded_path(rig: Rig, start: int) -> np.ndarray:
    """The commanded p_des of torso and arms (one row per tick, the model's group order) from tick ``start`` on."""
    return np.hstack([np.array([c.p_des for c in rig.sent[g][start:]]) for g in ("torso", "left_arm", "right_arm")])


def test_a_planned_move_through_a_via_rests_there_and_runs_straight_on_either_side():
    rig = Rig()
    rig.tick(20)
    start = len(rig.sent["torso"])
    outcome = rig.command(routed_move())
    assert outcome.accepted, outcome.message
    assert "through 1 via" in outcome.message
    rig.tick(round(15.0 / DT))
    assert all(rig.controller.modes[g] == Mode.HOLD for g in ("torso", "left_arm", "right_arm"))
    points = [commanded_path(rig, start - 1)[0]] + [np.concatenate([ROUTED_VIA[g] if k == 0 else ROUTED_GOAL[g]
                                                                    for g in ("torso", "left_arm", "right_arm")])
                                                    for k in range(2)]
    path = commanded_path(rig, start)
    at_via = int(np.argmin(np.abs(path - points[1]).max(axis=1)))
    assert np.abs(path[at_via] - points[1]).max() < 1e-9, "the move passes exactly through the via"
    speeds = np.hstack([np.array([c.v_des for c in rig.sent[g][start:]]) for g in ("torso", "left_arm", "right_arm")])
    assert np.abs(speeds[at_via]).max() < 1e-9, "at rest there"
    assert np.abs(path[-1] - points[2]).max() < 1e-9
    for piece, (a, b) in zip((path[:at_via + 1], path[at_via:]), zip(points[:-1], points[1:])):
        along = (piece - a) @ (b - a) / ((b - a) @ (b - a))
        off = np.abs(piece - (a + np.outer(along, b - a))).max()
        assert off < 1e-6, f"the commanded path leaves the straight line between the points by {off:.2e} rad"
        assert np.all(np.diff(along) >= -1e-9), "and runs along it one way"
    assert not rig.violations, rig.violations[:5]


def test_a_fast_planned_move_is_slowed_down_to_stay_within_the_torque_limits(monkeypatch):
    """The same move at the configured limits asks a joint for its whole torque limit (the feedforward clamped); the
    controller slows it down until the inverse dynamics of the plan stay within 95 % of every limit."""
    import r1_wbc.control.controller as controller

    def peak_feedforward(rig: Rig) -> tuple[float, float]:
        rig.tick(20)
        assert rig.command(routed_move()).accepted
        began, peak = rig.now, 0.0
        while any(rig.controller.modes[g] != Mode.HOLD for g in ("torso", "left_arm", "right_arm")):
            rig.tick()
            peak = max(peak, max(float(np.max(np.abs(rig.sent[g][-1].t_ff) / CONFIG.group(g).array("torque")))
                                 for g in ("torso", "left_arm", "right_arm")))
        return peak, rig.now - began

    monkeypatch.setattr(controller, "MOVE_SLOWDOWN_TRIES", 0)
    fast_peak, fast_duration = peak_feedforward(Rig())
    assert fast_peak >= 0.999, f"premise: at the configured limits the move asks {fast_peak:.0%} of a limit"
    monkeypatch.undo()
    rig = Rig()
    peak, duration = peak_feedforward(rig)
    assert peak <= 0.97, f"slowed down, the feedforward still asks {peak:.0%} of a torque limit"
    assert duration > fast_duration
    assert not [e for e in rig.events if "beyond the torque limit" in str(e)]
    assert not rig.violations, rig.violations[:5]


def test_a_pause_during_a_planned_move_ends_it_where_its_groups_stop():
    """A feedback gap of one group during a routed planned move: resumed alone, that group would leave the straight
    pieces that were checked, so the planned move ends: the paused group stops (jerk-limited) and holds there, the
    others brake to rest, nobody goes on to the via or the goal once feedback returns, and the event says why."""
    rig = Rig()
    rig.tick(20)
    assert rig.command(routed_move()).accepted
    rig.tick(round(0.6 / DT))  # under way to the via
    assert all(rig.controller.modes[g] == Mode.JOINT_MOVE for g in ("torso", "left_arm", "right_arm"))
    rig.silent = {"left_arm"}
    rig.tick(math.ceil((CONFIG.safety.feedback_timeout + CONFIG.safety.feedback_lost_timeout) / 2 / DT))
    assert rig.safe("left_arm") == SafeState.HOLD
    assert any("planned move ended: left_arm paused" in text for text in rig.event_texts())
    rig.silent = set()
    for _ in range(round(3.0 / DT)):  # the others brake to rest meanwhile
        rig.tick()
        if all(rig.controller.modes[g] == Mode.HOLD for g in ("torso", "left_arm", "right_arm")):
            break
    assert rig.safe("left_arm") == SafeState.OK
    stopped = {g: rig.controller.q_c[g].copy() for g in ("torso", "left_arm", "right_arm")}
    rig.tick(round(5.0 / DT))
    for group, pose in stopped.items():
        assert rig.controller.modes[group] == Mode.HOLD
        np.testing.assert_allclose(rig.controller.q_c[group], pose, atol=1e-9, err_msg=f"{group} moved on")
        assert np.abs(pose - ROUTED_VIA[group]).max() > 0.01, f"premise: {group} stopped short of the via"
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0
