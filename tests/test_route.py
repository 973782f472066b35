"""Routes of planned moves (:mod:`r1_wbc.planning.route`): a goal whose straight joint path runs into the robot, or
through poses an arm cannot hold, gets via configurations, and the path through them is checked here by sampling it
finely with coal's distances and Pinocchio's gravity directly (not the router's own samples or bounds); a path that
cannot be routed is an answer that says where it is obstructed."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from rig import CONFIG, ROBOT, Rig

from r1_wbc.control.commands import PlannedMove
from r1_wbc.control.controller import PLANNED_PATH_LOAD
from r1_wbc.planning.goal import GoalSolver, HandTarget
from r1_wbc.planning.sampling import HoldableSampler, ready_configuration
from r1_wbc.robot.model import GRIPPER_FRAMES, MOTOR_GROUPS

STEP = 0.005  # rad: the checks sample every path this finely (the router: 0.02)
PATH_LOAD = PLANNED_PATH_LOAD  # no pose on a routed path may hold more statically (the controller refuses)


@pytest.fixture(scope="module")
def solver() -> GoalSolver:
    return GoalSolver(ROBOT, CONFIG, time_budget=60.0)  # the starts decide, not the machine's load


def left_hand_goal(solver: GoalSolver, seed: int, fixed: tuple[str, ...]):
    """The routed goal for the left gripper's pose in a holdable configuration drawn with ``seed``, from ready."""
    start = ready_configuration(ROBOT, CONFIG)
    q = HoldableSampler(ROBOT, CONFIG, solver.exact).draw(np.random.default_rng(seed), start)
    pose = ROBOT.frame_pose(q, GRIPPER_FRAMES["left_arm"])
    return start, solver.solve(start, [HandTarget("left_arm", pose.translation, pose.rotation)], fixed, route=True)


def path_samples(points: list[np.ndarray]):
    """Configurations along the straight pieces between ``points`` (the model's), every :data:`STEP` rad."""
    for a, b in zip(points[:-1], points[1:]):
        for s in np.linspace(0.0, 1.0, max(int(np.ceil(np.abs(b - a).max() / STEP)), 1) + 1):
            yield a + s * (b - a)


def worst_along(solver: GoalSolver, points: list[np.ndarray]) -> tuple[float, float]:
    """The smallest coal distance (m) between the solver's pairs and the largest static load (share of its joint's
    configured torque limit, Pinocchio's ``g(q)``: the configured payloads are none) along the path."""
    data = ROBOT.model.createData()
    index = np.concatenate([ROBOT.v_index[g] for g in MOTOR_GROUPS])
    limits = np.concatenate([CONFIG.group(g).array("torque") for g in MOTOR_GROUPS])
    distance, load = np.inf, 0.0
    for q in path_samples(points):
        distance = min(distance, solver.exact.closest(q)[0])
        load = max(load, float(np.max(np.abs(pin.computeGeneralizedGravity(ROBOT.model, data, q)[index]) / limits)))
    return distance, load


def test_payloads_are_none_so_plain_gravity_is_the_reference():
    assert all(payload.mass == 0.0 for payload in CONFIG.payloads.values())


def test_a_goal_whose_straight_path_sweeps_the_hand_through_the_torso_is_routed_around_it(solver):
    start, goal = left_hand_goal(solver, 21, ("right_arm",))
    assert goal.reached, goal.message
    straight = worst_along(solver, [start, goal.q])
    assert straight[0] < -0.01, f"premise: the straight path is {straight[0] * 1e3:.0f} mm into contact"
    assert goal.vias
    distance, load = worst_along(solver, [start, *goal.vias, goal.q])
    assert distance > 0.0, f"the routed path comes {distance * 1e3:.1f} mm apart"
    assert load <= PATH_LOAD
    for via in goal.vias:  # the vias move only the groups that may move, inside their ranges
        assert np.array_equal(ROBOT.get_group(via, "right_arm"), ROBOT.get_group(start, "right_arm"))
        for group in MOTOR_GROUPS:
            section = CONFIG.group(group)
            assert np.all(ROBOT.get_group(via, group) >= section.array("position_lower"))
            assert np.all(ROBOT.get_group(via, group) <= section.array("position_upper"))


def test_a_goal_whose_straight_path_overloads_the_shoulder_is_routed_through_poses_it_holds(solver):
    start, goal = left_hand_goal(solver, 28, ("torso", "right_arm"))
    assert goal.reached, goal.message
    straight = worst_along(solver, [start, goal.q])
    assert straight[1] > PATH_LOAD, f"premise: the straight path loads a joint to {straight[1]:.0%}"
    distance, load = worst_along(solver, [start, *goal.vias, goal.q])
    assert load <= PATH_LOAD, f"the routed path loads a joint to {load:.0%} of its limit"
    assert distance > 0.0


def test_a_path_that_cannot_be_routed_is_an_answer_naming_its_obstruction(solver):
    """No time to search (a budget of 0 s): no vias, and the obstruction of the straight path, in words."""
    start, goal = left_hand_goal(solver, 21, ("right_arm",))
    a, b = start[solver.index], goal.q[solver.index]
    right = np.isin(solver.index, ROBOT.q_index["right_arm"])  # kept where it is, as the solve kept it
    lower, upper = np.where(right, a, solver.lower), np.where(right, a, solver.upper)
    route = solver.router.route(start, a, b, lower, upper, time_budget=0.0)
    assert not route.clear and not route.vias
    straight = solver.router.obstruction(start, a, b)
    assert (route.obstruction.pair, route.obstruction.s) == (straight.pair, straight.s)
    assert route.obstruction.distance == pytest.approx(straight.distance, abs=1e-6)
    assert str(route.obstruction).endswith("of the way") and "mm apart" in str(route.obstruction)
    assert solver.router.route(start, a, b, lower, upper, time_budget=60.0).clear  # the same with time to search


def test_a_clear_straight_path_gets_no_vias(solver):
    start = ready_configuration(ROBOT, CONFIG)
    hand = ROBOT.frame_pose(start, GRIPPER_FRAMES["left_arm"])
    goal = solver.solve(start, [HandTarget("left_arm", hand.translation + np.array([0.05, 0.0, 0.05]),
                                           hand.rotation)], ("torso", "right_arm"), route=True)
    assert goal.reached, goal.message
    assert goal.vias == ()


def test_the_controller_refuses_the_straight_path_the_router_goes_around_and_takes_the_routed_one(solver):
    """The goal of the shoulder's overload as a planned move: straight, it is refused with where a joint would be
    overloaded and nothing moves; through the router's vias it is accepted."""
    start, goal = left_hand_goal(solver, 28, ("torso", "right_arm"))
    rig = Rig()
    rig.tick(20)
    before = {g: rig.controller.q_c[g].copy() for g in MOTOR_GROUPS}
    straight = PlannedMove({"left_arm": ROBOT.get_group(goal.q, "left_arm")}, (), "test")
    outcome = rig.command(straight)
    assert not outcome.accepted
    assert "left_arm_joint" in outcome.message and "against gravity" in outcome.message, outcome.message
    rig.tick(10)
    assert all(np.array_equal(rig.controller.q_c[g], before[g]) for g in MOTOR_GROUPS)
    routed = PlannedMove(straight.positions, (), "test", tuple({"left_arm": ROBOT.get_group(via, "left_arm")}
                                                                for via in goal.vias))
    outcome = rig.command(routed)
    assert outcome.accepted, outcome.message


# The left gripper 18 mm into torso_link4 (a path may start there and move away), while the right arm's straight
# path from ready to RIGHT_INTO_LEFT brings the right gripper 3 mm into the left one: a different pair, shallower
# than the first, so the smallest distance along the path never falls below the start's.
LEFT_INTO_TORSO = [2.2378, 2.3243, -0.7223, -2.3356, 0.3643, 0.3309]
RIGHT_INTO_LEFT = [-2.0538, 2.7968, -0.7409, 1.6319, 1.3094, 1.1325]


def test_a_path_that_starts_in_one_contact_is_obstructed_by_another_it_makes(solver):
    start = ready_configuration(ROBOT, CONFIG)
    ROBOT.set_group(start, "left_arm", np.array(LEFT_INTO_TORSO))
    end = start.copy()
    ROBOT.set_group(end, "right_arm", np.array(RIGHT_INTO_LEFT))
    distance, pair = solver.exact.closest(start)
    assert distance < -0.015 and pair == "left_gripper_link/torso_link4", "premise"
    obstruction = solver.router.obstruction(start, start[solver.index], end[solver.index])
    assert obstruction is not None and "right" in obstruction.pair, obstruction
    assert obstruction.distance < 0.0
