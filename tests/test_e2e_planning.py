"""The planner over real ROS 2 (``r1-wbc planner``) beside the controller and the simulated R1: ``/r1_wbc/check_reach``
answers from the controller's ``/joint_states``, its configurations are checked with Pinocchio here, and nothing
moves while it plans; one-shot hand targets on the vendor's topic are planned and moved to (a target the live IK
alone stalls before: tests/test_planned_moves.py), an unreachable one is refused with the planner's answer and
nothing moves, and a new target during a planned move takes over without a jump."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped
from r1_wbc_msgs.srv import CheckReach, PlanHands
from sensor_msgs.msg import JointState

from harness import CLOCK_JITTER, Stack, assert_commands_within_limits, assert_invariants, stamp_seconds
from test_e2e_base import BaseWatch

from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.planning.sampling import HoldableSampler, ready_configuration
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import (GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, TORSO_FRAME, RobotModel, matrix_quaternion,
                                planar_pose)
from r1_wbc.tasks.schema import TASKS_DIR

CONFIG = load_config()
ROBOT = RobotModel()
TIMEOUT = 60.0  # s for an answer (the planner's first search builds its problem)
# The controller waits this long for the planner's answers here (the configured 5 s, then the live IK, is for a
# planner that is gone; the planner's first searches on this loaded machine, with CasADi's virtual machine, are slow).
PLANNING = {"planning": {"timeout": TIMEOUT}}
JOINT_TARGET_TOPICS = {"torso": "/motion_target/target_joint_state_torso",
                       "left_arm": "/motion_target/target_joint_state_arm_left",
                       "right_arm": "/motion_target/target_joint_state_arm_right"}


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("planning"), config_overrides=PLANNING) as stack:
        stack.wait_for_commands()
        stack.start_process("planner", "planner", "--config", str(stack.config_path), "--no-compile")
        # Synchronised on the planner's state: its service is up before its first /joint_states has arrived (and
        # answers "no /joint_states yet" then, as it should; CI once ran the module in that second).
        stack.wait_until(lambda: not stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request(),
                                                timeout=TIMEOUT).message.startswith("no /joint_states yet"),
                         TIMEOUT, "the planner's first /joint_states")
        stack.wait_until(lambda: stack.controller_status is not None and stack.controller_status.planner == "ready",
                         TIMEOUT, "the controller's link to the planner")
        yield stack


def pose_stamped(pose: pin.SE3, frame: str, position_only: bool = False) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pose.translation)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (0.0, 0.0, 0.0, 0.0) if position_only else matrix_quaternion(pose.rotation)
    return msg


def hard_target() -> dict[str, pin.SE3]:
    """Both hands' poses (base_link) of a holdable configuration with the left hand 25 cm behind its ready place."""
    start = ready_configuration(ROBOT, CONFIG)
    ready_x = ROBOT.frame_pose(start, GRIPPER_FRAMES["left_arm"]).translation[0]
    sampler = HoldableSampler(ROBOT, CONFIG, SelfCollisions(ROBOT, [("left_gripper_link", "base_link")]))
    q = sampler.draw(np.random.default_rng(11), start,
                     lambda q: ROBOT.frame_pose(q, GRIPPER_FRAMES["left_arm"]).translation[0] < ready_x - 0.25)
    return {arm: ROBOT.frame_pose(q, frame) for arm, frame in GRIPPER_FRAMES.items()}


def test_check_reach_answers_with_a_configuration_that_reaches_and_nothing_moves(stack):
    poses = hard_target()
    measured = stack.configuration()
    torso = ROBOT.frame_pose(measured, TORSO_FRAME)
    request = CheckReach.Request(left=pose_stamped(poses["left_arm"], "base_link"),
                                 right=pose_stamped(torso.actInv(poses["right_arm"]), TORSO_FRAME))
    hands_before = {arm: stack.hand_position(arm) for arm in GRIPPER_FRAMES}
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", request, timeout=TIMEOUT)
    assert answer.reachable, answer.message
    assert answer.message == "reached" and list(answer.arms) == ["left_arm", "right_arm"]
    # the configuration, checked here with Pinocchio: the hands where asked, within the ranges
    q = measured.copy()
    names = list(ROBOT.model.names)
    for joint, value in zip(answer.joint_names, answer.positions):
        q[ROBOT.model.joints[names.index(joint)].idx_q] = value
    for arm, frame in GRIPPER_FRAMES.items():
        reached = ROBOT.frame_pose(q, frame)
        assert np.linalg.norm(reached.translation - poses[arm].translation) < 0.004, arm
        assert np.linalg.norm(pin.log3(poses[arm].rotation.T @ reached.rotation)) < np.radians(2.0), arm
    for group in ("torso", "left_arm", "right_arm"):
        section, values = CONFIG.group(group), ROBOT.get_group(q, group)
        assert np.all(values >= section.array("position_lower")) and np.all(values <= section.array("position_upper"))
    assert answer.clearance >= CONFIG.ik.collision_margin - 1e-3
    # nothing moved: the hands where they were (the controller holds)
    for arm, before in hands_before.items():
        assert np.linalg.norm(stack.hand_position(arm) - before) < 0.002, arm


def test_an_unreachable_target_is_answered_with_its_residual(stack):
    far = pin.SE3(np.eye(3), np.array([2.5, 0.3, 1.0]))
    # (a budget no run spends: the search from a moved base is what is asked about, not this machine's load)
    answer = stack.call(CheckReach, "/r1_wbc/check_reach",
                        CheckReach.Request(left=pose_stamped(far, "base_link", position_only=True), time_budget=30.0),
                        timeout=TIMEOUT)
    assert not answer.reachable
    assert "left_arm unreachable by" in answer.message and answer.position_error[0] > 1.0
    assert len(answer.positions) == 16  # the nearest configuration found
    # from where it would be reached: the base over a metre forward (the rig checks such answers with Pinocchio:
    # tests/test_planning.py)
    assert "; reachable with the base moved by (+" in answer.message, answer.message
    assert len(answer.base_displacement) == 3 and 1.0 < answer.base_displacement[0] < 3.0


def test_malformed_requests_are_refused_with_what_was_wrong(stack):
    pose = pin.SE3(np.eye(3), np.array([0.4, 0.2, 1.0]))
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request(left=pose_stamped(pose, "map")))
    assert not answer.reachable and answer.message.startswith("refused: left_arm target in frame 'map'")
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request())
    assert answer.message.startswith("refused: no target")
    bad = pose_stamped(pose, "base_link")
    bad.pose.orientation.x = 0.7  # not a unit quaternion
    answer = stack.call(CheckReach, "/r1_wbc/check_reach", CheckReach.Request(right=bad))
    assert answer.message.startswith("refused: right_arm target orientation is not a unit quaternion")


def send_pose(stack: Stack, pose: pin.SE3, frame: str = "base_link") -> None:
    """One pose target on the vendor's topic for the left hand, as a one-shot client sends it."""
    stack.publish(PoseStamped, "/motion_target/target_pose_arm_left", pose_stamped(pose, frame))


def hand_error(stack: Stack, pose: pin.SE3) -> tuple[float, float]:
    """Position (m) and orientation (rad) error of the left hand (FK of the fed-back joints) against ``pose``."""
    reached = ROBOT.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"])
    return (float(np.linalg.norm(reached.translation - pose.translation)),
            float(np.linalg.norm(pin.log3(pose.rotation.T @ reached.rotation))))


def test_an_unreachable_one_shot_target_is_refused_with_the_planners_answer_and_nothing_moves(stack):
    before = stack.configuration()
    rejected = stack.controller_status.rejected_count
    stack.publish(PoseStamped, "/motion_target/target_pose_arm_left",
                  pose_stamped(pin.SE3(np.eye(3), np.array([1.8, 0.3, 1.0])), "base_link", position_only=True))
    stack.wait_until(lambda: stack.controller_status.rejected_count > rejected, TIMEOUT, "the planner's refusal")
    # (the planner may also have spent its budget first: "timed out after … ms (k starts); best: left_arm …")
    assert stack.last_rejection().split(" ", 1)[1].startswith("left_arm pose target: planner: ")
    assert "left_arm unreachable by" in stack.last_rejection() and "not moving" in stack.last_rejection()
    assert np.abs(stack.configuration() - before).max() < 0.01  # the controller holds (sag aside)
    assert stack.group("left_arm").mode == "hold"


def test_a_one_shot_target_behind_is_reached_by_a_planned_move_within_every_limit(stack):
    pose = hard_target()["left_arm"]
    send_pose(stack, pose)
    stack.wait_until(lambda: stack.group("left_arm").mode == "joint_move", TIMEOUT, "the planned move's start")
    stack.wait_until(lambda: stack.group("left_arm").mode == "hold" and stack.group("torso").mode == "hold", 20.0,
                     "the planned move's arrival")
    stack.wait_until(lambda: hand_error(stack, pose)[0] < 0.003 and hand_error(stack, pose)[1] < np.radians(1.5),
                     5.0, "the left hand at its target (3 mm, 1.5°)")
    assert "planned move of" in stack.log("controller")
    assert_invariants(stack)
    assert_commands_within_limits(stack, CONFIG)


def test_a_new_target_during_a_planned_move_takes_over_without_a_jump(stack):
    """From where the last test left the hand, a one-shot target at the ready pose's hand, and 0.6 s into that move
    (after the stream window: a one-shot target again) another: the second plan starts from the moving state, so
    v_des changes by no more than the acceleration limit allows between commands, and the hand arrives there."""
    ready = ready_configuration(ROBOT, CONFIG)
    first = ROBOT.frame_pose(ready, GRIPPER_FRAMES["left_arm"])
    second = pin.SE3(first.rotation, first.translation + np.array([0.05, 0.05, -0.05]))
    send_pose(stack, first)
    stack.wait_until(lambda: stack.group("left_arm").mode == "joint_move", TIMEOUT, "the first planned move")
    started = time.monotonic()
    stack.wait_until(lambda: time.monotonic() - started > 0.6, 2.0, "0.6 s of the first move")
    with stack.lock:
        from_index = len(stack.commands["left_arm"])
    moves = stack.log("controller").count("planned move of")
    send_pose(stack, second)
    stack.wait_until(lambda: stack.log("controller").count("planned move of") > moves, TIMEOUT,
                     "the second planned move")
    stack.wait_until(lambda: stack.group("left_arm").mode == "hold" and stack.group("torso").mode == "hold", 20.0,
                     "the second move's arrival")
    stack.wait_until(lambda: hand_error(stack, second)[0] < 0.003, 5.0, "the left hand at the second target")
    with stack.lock:
        messages = [msg for _t, msg in stack.commands["left_arm"][from_index - 10:] if msg.name == "left_arm"]
    stamps = np.array([stamp_seconds(msg) for msg in messages])
    v_des = np.array([list(msg.v_des) for msg in messages])
    rate = np.abs(np.diff(v_des, axis=0)) / (np.diff(stamps) + CLOCK_JITTER)[:, None]
    limit = CONFIG.group("left_arm").array("acceleration")
    assert np.all(rate <= limit * 1.05 + 1e-6), (rate.max(axis=0), limit)
    assert_invariants(stack)


def plan_hands(stack: Stack, **poses: PoseStamped) -> PlanHands.Response:
    return stack.call(PlanHands, "/r1_wbc/plan_hands", PlanHands.Request(**poses), timeout=TIMEOUT + 5.0)


def test_plan_hands_refuses_bad_and_unreachable_requests_and_nothing_moves(stack):
    before = stack.configuration()
    answer = plan_hands(stack)
    assert not answer.success and answer.message == (
        "plan hands: no pose given (an empty frame_id is no target, for both hands); not moving")
    bad = pose_stamped(pin.SE3(np.eye(3), np.array([0.4, 0.2, 1.0])), "base_link")
    bad.pose.position.y = float("nan")
    answer = plan_hands(stack, right=bad)
    assert not answer.success and answer.message.startswith("plan hands: right_arm pose target: non-finite value")
    answer = plan_hands(stack, left=pose_stamped(pin.SE3(np.eye(3), np.array([0.4, 0.2, 1.0])), "map"))
    assert not answer.success and "unknown frame 'map'" in answer.message
    far = pin.SE3(np.eye(3), np.array([1.8, 0.3, 1.0]))
    answer = plan_hands(stack, left=pose_stamped(far, "base_link", position_only=True))
    assert not answer.success and answer.message.startswith("plan hands: planner: ")
    assert "left_arm unreachable by" in answer.message and answer.message.endswith("not moving")
    assert np.abs(stack.configuration() - before).max() < 0.01  # the controller holds (sag aside)
    assert stack.group("left_arm").mode == "hold" and stack.group("right_arm").mode == "hold"


def test_plan_hands_moves_both_hands_to_a_planned_goal_and_answers_as_the_move_starts(stack):
    """Both hands of the hard target at once (from the ready pose: the tests before left the hand elsewhere): the
    service answers once the planned move has started, and both hands arrive (FK of the fed-back joints)."""
    ready = ready_configuration(ROBOT, CONFIG)
    back = {arm: ROBOT.frame_pose(ready, frame) for arm, frame in GRIPPER_FRAMES.items()}
    answer = plan_hands(stack, left=pose_stamped(back["left_arm"], "base_link"),
                        right=pose_stamped(back["right_arm"], "base_link"))
    assert answer.success, answer.message
    stack.wait_until(lambda: stack.group("left_arm").mode == "hold" and stack.group("torso").mode == "hold", 20.0,
                     "the move back to the ready pose's hands")
    poses = hard_target()
    answer = plan_hands(stack, left=pose_stamped(poses["left_arm"], "base_link"),
                        right=pose_stamped(poses["right_arm"], "base_link"))
    assert answer.success, answer.message
    assert answer.message.startswith("planned move of ") and "planned for left_arm, right_arm" in answer.message, (
        answer.message)
    stack.wait_until(lambda: all(stack.group(group).mode == "hold" for group in ("torso", "left_arm", "right_arm")),
                     20.0, "the planned move's arrival")

    def at_targets() -> bool:
        q = stack.configuration()
        for arm, goal in poses.items():
            reached = ROBOT.frame_pose(q, GRIPPER_FRAMES[arm])
            if (np.linalg.norm(reached.translation - goal.translation) >= 0.003
                    or np.linalg.norm(pin.log3(goal.rotation.T @ reached.rotation)) >= np.radians(1.5)):
                return False
        return True

    stack.wait_until(at_targets, 5.0, "both hands at their targets (3 mm, 1.5°)")
    assert_invariants(stack)
    assert_commands_within_limits(stack, CONFIG)


def run_task(stack: Stack, path, tmp_path, name: str = "task") -> tuple[int, str]:
    """``r1-wbc task path`` against this module's stack, to its end: its exit code and log."""
    task = stack.start_process(name, "task", str(path), "--config", str(stack.config_path), "--runs-dir",
                               str(tmp_path), "--no-record")
    stack.wait_until(lambda: task.poll() is not None, 300.0, f"the task's end ({name}.log: {stack.tmp_path})")
    return task.returncode, stack.log(name)


def test_a_task_file_with_planned_hand_steps_runs_through_plan_hands(stack, tmp_path):
    """``r1-wbc task tasks/plan_reach.yaml`` against this module's controller and planner: its planned steps (the
    left hand behind the shoulder, then back) pass, each measured on the fed-back joints by the task runner."""
    code, log = run_task(stack, TASKS_DIR / "plan_reach.yaml", tmp_path)
    assert code == 0, log[-3000:]
    assert "[2/4] left hand behind the shoulder, right hand high: passed" in log, log[-3000:]
    assert "[3/4] back to the ready pose's hands: passed" in log, log[-3000:]
    assert_invariants(stack)
    assert_commands_within_limits(stack, CONFIG)


def test_a_target_whose_straight_path_runs_through_the_torso_is_reached_through_the_planners_via(stack):
    """The left hand's target of tests/test_route.py (from the ready pose, the right arm kept): the straight joint path
    there sweeps the gripper 22 mm into torso_link1. The planner answers with a via; plan_hands moves through it and
    the hand arrives (FK of the fed-back joints); coal finds the fed-back configurations clear all the way."""
    from r1_wbc.planning.goal import GoalSolver
    exact = GoalSolver(ROBOT, CONFIG).exact
    ready = ready_configuration(ROBOT, CONFIG)
    for group in MOTOR_GROUPS:  # to the ready pose's joints (plan_hands plans from the commanded configuration)
        stack.publish(JointState, JOINT_TARGET_TOPICS[group], JointState(position=list(CONFIG.ready_pose[group])))
    stack.wait_until(lambda: all(np.abs(stack.positions(g) - CONFIG.ready_pose[g]).max() < 0.01 for g in MOTOR_GROUPS)
                     and all(stack.group(g).mode == "hold" for g in MOTOR_GROUPS), 30.0, "the ready pose")
    q = HoldableSampler(ROBOT, CONFIG, exact).draw(np.random.default_rng(21), ready)
    target = ROBOT.frame_pose(q, GRIPPER_FRAMES["left_arm"])
    question = CheckReach.Request()
    question.left = pose_stamped(target, "base_link")
    question.fixed_groups = ["right_arm"]
    question.start_joint_names = [joint for group in MOTOR_GROUPS for joint in GROUP_JOINTS[group]]
    question.start_positions = [float(v) for group in MOTOR_GROUPS for v in CONFIG.ready_pose[group]]
    question.time_budget = 30.0  # the searches decide, not this loaded machine (the planner runs uncompiled here)
    reply = stack.call(CheckReach, "/r1_wbc/check_reach", question, timeout=TIMEOUT)
    assert reply.reachable, reply.message
    assert reply.via_positions and len(reply.via_positions) % len(reply.joint_names) == 0
    began = time.monotonic()
    answer = stack.call(PlanHands, "/r1_wbc/plan_hands",
                        PlanHands.Request(left=pose_stamped(target, "base_link"), time_budget=30.0),
                        timeout=TIMEOUT + 5.0)
    assert answer.success, answer.message
    assert "through" in answer.message and "via" in answer.message, answer.message
    closest, where = np.inf, ""

    def arrived() -> bool:
        nonlocal closest, where
        configuration = stack.configuration()
        distance, pair = exact.closest(configuration)
        if distance < closest:  # what was nearest, when, and what the groups were doing then (for a failure)
            closest = distance
            where = (f"{pair} at {time.monotonic() - began:.2f} s, modes " +
                     ", ".join(f"{g} {stack.group(g).mode}" for g in MOTOR_GROUPS))
        reached = ROBOT.frame_pose(configuration, GRIPPER_FRAMES["left_arm"])
        return (all(stack.group(g).mode == "hold" for g in ("torso", "left_arm"))
                and np.linalg.norm(reached.translation - target.translation) < 0.003
                and np.linalg.norm(pin.log3(target.rotation.T @ reached.rotation)) < np.radians(1.5))

    stack.wait_until(arrived, 30.0, "the left hand at its target through the via (3 mm, 1.5°)")
    assert closest > 0.0, f"the fed-back configuration came {-closest * 1e3:.1f} mm into contact on the way: {where}"
    assert time.monotonic() - began < 30.0
    assert_invariants(stack)
    assert_commands_within_limits(stack, CONFIG)


def after_feedback(stack: Stack, watch: BaseWatch) -> None:
    """Wait (10 s at most) until feedback of every motor group, a true base pose and odometry stamped after now have
    arrived."""
    now = stack.node.get_clock().now().nanoseconds * 1e-9
    stack.wait_until(lambda: watch.sim_time() > now and watch.odom[-1][0] > now
                     and all(stack.stamped[g][-1][0] > now for g in MOTOR_GROUPS), 10.0,
                     "feedback, base poses and odometry from after now")


def test_a_hand_goal_beyond_reach_is_reached_with_the_base_driven_where_the_planner_says(stack, tmp_path):
    """``r1-wbc task tasks/reach_beyond.yaml``: the left hand's goal 1.2 m ahead and 0.2 m up is out of the arms'
    and torso's reach; the task asks the planner, drives the base by the displacement it names, and reaches the goal
    by a planned move from there. Checked on the simulator's true base pose (not the controller's odometry, within
    its drift) and, to the step's tolerances, in odom; every command within limits."""
    watch = BaseWatch(stack)
    stack.wait_until(lambda: watch.truth and watch.odom, 10.0, "base poses and odometry")
    ready = tmp_path / "ready.yaml"  # first to the ready pose, so that the goal is known before the task starts
    ready.write_text("name: ready\nsteps:\n  - move_joints: {pose: ready}\n")
    code, log = run_task(stack, ready, tmp_path, "ready")
    assert code == 0, log[-3000:]
    # The goal from feedback, poses and odometry from after the ready move's end: the observer's queues can lag the
    # robot by a second (a fresh clone's run took the goal from the pose before the move: the hand "missed" it by
    # 1.19 m and 3.05 rad while the task, which reads the controller's status, passed)
    after_feedback(stack, watch)
    hand = ROBOT.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"]).homogeneous
    ahead = np.eye(4)
    ahead[:3, 3] = [1.2, 0.0, 0.2]  # base_link axes, from the hand's place, its orientation kept
    goal_true = planar_pose(*watch.last("truth")) @ ahead @ hand
    goal_odom = planar_pose(*watch.last("odom")) @ ahead @ hand
    start = watch.last("truth")
    code, log = run_task(stack, TASKS_DIR / "reach_beyond.yaml", tmp_path, "reach_beyond")
    assert code == 0, log[-3000:]
    # Measured on feedback, poses and odometry from after the task's end: the observer's queues can lag the robot
    # by a second on this loaded machine (a configuration read from them at once was the hand's mid-move one).
    after_feedback(stack, watch)
    assert "[2/2] left hand 1.2 m ahead, the base moving for it: passed" in log, log[-3000:]
    assert "base moved by (+" in log, log[-3000:]
    moved = watch.last("truth") - start
    assert np.hypot(moved[0], moved[1]) > 0.2, moved  # the base really moved
    hand = ROBOT.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"]).homogeneous
    for base, goal, (bound_m, bound_rad) in ((watch.last("odom"), goal_odom, (0.005 + 1e-3, 0.05 + 0.01)),
                                             (watch.last("truth"), goal_true, (0.2, np.radians(15.0)))):
        reached = planar_pose(*base) @ hand
        error_m = float(np.linalg.norm(reached[:3, 3] - goal[:3, 3]))
        error_rad = float(np.linalg.norm(pin.log3(reached[:3, :3].T @ goal[:3, :3])))
        assert error_m <= bound_m and error_rad <= bound_rad, (error_m, error_rad, watch.last("odom"),
                                                               watch.last("truth"))
    assert_invariants(stack)
    assert_commands_within_limits(stack, CONFIG)
