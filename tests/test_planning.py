"""The planning core: symbolic kinematics and gravity, smooth clearances, the SQP, and whole-body goal configurations,
each checked against what we did not write (Pinocchio, coal, closed-form answers)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.planning.clearance import Clearances
from r1_wbc.planning.compiled import compile_function, library_path
from r1_wbc.planning.goal import GoalSolver, HandTarget
from r1_wbc.planning.sampling import HoldableSampler, ready_configuration
from r1_wbc.planning.sqp import GaussNewtonSQP
from r1_wbc.planning.symbolic import PointMass, SymbolicModel
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import ARMS, GRIPPER_FRAMES, MOTOR_GROUPS, RobotModel

ROBOT = RobotModel()
CONFIG = load_config()


def random_configurations(count: int, seed: int) -> list[np.ndarray]:
    model = ROBOT.model
    pin.seed(seed)
    return [pin.randomConfiguration(model, np.maximum(model.lowerPositionLimit, -3.0),
                                    np.minimum(model.upperPositionLimit, 3.0)) for _ in range(count)]


def test_symbolic_frames_and_gravity_are_pinocchios_with_a_payload():
    payload = PointMass("left_gripper_link", 1.5, (0.05, 0.0, 0.01))
    symbolic = SymbolicModel(ROBOT, [payload])
    q = ca.SX.sym("q", ROBOT.model.nq)
    placements = symbolic.joint_placements(q)
    frames = ("torso_link4", "left_gripper_link", "right_gripper_link")
    function = ca.Function("f", [q], [symbolic.gravity(q, placements),
                                      *[m for f in frames for m in symbolic.frame_pose(q, f, placements)]])
    # Pinocchio's own model with the payload added to the gripper's body, as an independent reference
    model = ROBOT.model.copy()
    frame = model.frames[model.getFrameId(payload.frame)]
    extra = pin.Inertia.FromSphere(payload.mass, 0.0)
    extra.lever = frame.placement.act(np.array(payload.com))
    model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + extra
    data = model.createData()
    for configuration in random_configurations(20, 1):
        gravity, *poses = function(configuration)
        np.testing.assert_allclose(np.asarray(gravity).ravel(), pin.computeGeneralizedGravity(model, data,
                                                                                             configuration),
                                   atol=1e-9)
        pin.framesForwardKinematics(model, data, configuration)
        for k, name in enumerate(frames):
            expected = data.oMf[model.getFrameId(name)]
            np.testing.assert_allclose(np.asarray(poses[2 * k]), expected.rotation, atol=1e-12)
            np.testing.assert_allclose(np.asarray(poses[2 * k + 1]).ravel(), expected.translation, atol=1e-12)


def test_smooth_clearances_never_exceed_coals_exact_distances():
    pairs = [("left_gripper_link", "base_link"), ("left_arm_link4", "torso_link1"), ("left_gripper_link",
             "right_gripper_link"), ("right_arm_link3", "zed_link"), ("left_arm_link5", "torso_link4")]
    symbolic, clearances, exact = SymbolicModel(ROBOT), Clearances(ROBOT, pairs), SelfCollisions(ROBOT, pairs)
    assert exact.pairs == pairs
    q = ca.SX.sym("q", ROBOT.model.nq)
    function = ca.Function("c", [q], [clearances.expressions(symbolic.joint_placements(q))])
    close = 0
    for configuration in random_configurations(300, 2):
        smooth = np.asarray(function(configuration)).ravel()
        distances = exact.distances(configuration)
        assert np.all(smooth <= distances + 1e-9), (smooth - distances, pairs)
        near = distances < 0.1
        close += int(near.sum())
        # conservative, but not far off where it matters (near): within the covers' inflation and smoothing
        assert np.all(distances[near] - smooth[near] < 0.035), distances[near] - smooth[near]
    assert close > 20  # the random configurations did bring pairs near each other


def test_the_sqp_solves_a_constrained_least_squares_problem_with_a_known_answer():
    """min ‖x − (2, 1)‖² with ‖x‖² ≤ 1 and x₂ ≥ 0.6: the answer is (0.8, 0.6) (the circle meets the line)."""
    target = np.array([2.0, 1.0])

    def linearise(x):
        return x - target, np.eye(2), np.array([x @ x, x[1]]), np.vstack([2.0 * x, [0.0, 1.0]])

    for qp_solver in ("osqp", "daqp"):
        result = GaussNewtonSQP(qp_solver=qp_solver, damping=0.0, decrease_tolerance=1e-12).solve(
            linearise, np.zeros(2), np.full(2, -5.0), np.full(2, 5.0), np.array([-np.inf, 0.6]),
            np.array([1.0, np.inf]))
        np.testing.assert_allclose(result.x, [0.8, 0.6], atol=1e-4)
        assert result.violation < 1e-5


def test_an_sqp_cut_short_goes_on_from_its_iterate_as_if_it_had_not_stopped():
    """The goal solver gives each start a few iterations, then goes on with the promising ones from where they
    stopped: the iterate is the SQP's whole state, so 3 + the rest iterations end where one run does. Rosenbrock's
    valley as residuals, (10·(x₂ − x₁²), 1 − x₁), inside the disc ‖x‖² ≤ 1.5: the answer lies on the circle."""

    def linearise(x):
        residual = np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])
        jacobian = np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])
        return residual, jacobian, np.array([x @ x]), 2.0 * x[None, :]

    bounds = (np.full(2, -2.0), np.full(2, 2.0), np.array([-np.inf]), np.array([1.5]))
    sqp = GaussNewtonSQP(qp_solver="daqp")
    whole = sqp.solve(linearise, np.array([-1.0, 1.0]), *bounds)
    part = sqp.solve(linearise, np.array([-1.0, 1.0]), *bounds, max_iterations=3)
    assert part.status == "iteration limit" and whole.iterations > 3
    rest = sqp.solve(linearise, part.x, *bounds, max_iterations=sqp.max_iterations - 3)
    np.testing.assert_allclose(rest.x, whole.x, atol=1e-9)
    assert part.iterations + rest.iterations == whole.iterations
    assert whole.x @ whole.x == pytest.approx(1.5, abs=1e-2) and whole.cost < 0.1


def test_a_compiled_function_gives_the_same_values_and_is_built_once(tmp_path):
    x = ca.SX.sym("x", 3)
    function = ca.Function("probe", [x], [ca.sin(x) * ca.sumsqr(x), ca.jacobian(ca.sin(x) * ca.sumsqr(x), x)])
    compiled = compile_function(function, tmp_path)
    value = np.array([0.3, -1.2, 2.0])
    for ours, theirs in zip(compiled(value), function(value)):
        np.testing.assert_allclose(np.asarray(ours), np.asarray(theirs), atol=1e-12)
    built = library_path(function, tmp_path).stat().st_mtime_ns
    compile_function(function, tmp_path)
    assert library_path(function, tmp_path).stat().st_mtime_ns == built


@pytest.fixture(scope="module")
def solver() -> GoalSolver:
    # A budget no run spends: the answers depend on the starts alone, not on the machine's load (with the default
    # 2 s, beside a soak, the starts were cut short and fewer than 7 of the 8 holdable targets were reached)
    return GoalSolver(ROBOT, CONFIG, solver="sqp", rng_seed=0, time_budget=60.0)


def check_goal(goal, targets: list[HandTarget], solver: GoalSolver) -> None:
    """The answer checked with Pinocchio and coal, against the configured limits; the hands seen from where the
    base stood before its reported displacement (``goal.base``: x, y, yaw)."""
    q = goal.q
    data = ROBOT.model.createData()
    pin.framesForwardKinematics(ROBOT.model, data, q)
    moved = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, goal.base[2]), np.array([goal.base[0], goal.base[1], 0.0]))
    base = data.oMf[ROBOT.model.getFrameId("base_link")]
    for target in targets:
        pose = moved * base.actInv(data.oMf[ROBOT.model.getFrameId(GRIPPER_FRAMES[target.arm])])
        assert np.linalg.norm(pose.translation - target.position) <= 0.003
        if target.rotation is not None:
            assert np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)) <= np.radians(1.5)
    torques = pin.computeGeneralizedGravity(ROBOT.model, data, q)
    for group in MOTOR_GROUPS:
        section = CONFIG.group(group)
        positions = ROBOT.get_group(q, group)
        assert np.all(positions >= section.array("position_lower")) and np.all(
            positions <= section.array("position_upper"))
        share = CONFIG.ik.torso_static_torque_share if group == "torso" else CONFIG.ik.arm_static_torque_share
        assert np.all(np.abs(torques[ROBOT.v_index[group]]) <= share * section.array("torque") + 1e-6), group
    assert solver.exact.closest(q)[0] >= CONFIG.ik.collision_margin - 1e-3


def test_goal_configurations_reach_holdable_targets_within_every_limit(solver):
    sampler = HoldableSampler(ROBOT, CONFIG, solver.exact)
    rng = np.random.default_rng(5)
    start = ready_configuration(ROBOT, CONFIG)
    reached = 0
    for k in range(8):
        poses = ROBOT.frame_poses(sampler.draw(rng, start), list(GRIPPER_FRAMES.values()))
        targets = [HandTarget(arm, poses[GRIPPER_FRAMES[arm]].translation, poses[GRIPPER_FRAMES[arm]].rotation)
                   for arm in (ARMS if k % 2 else ARMS[:1])]
        goal = solver.solve(start, targets)
        if goal.reached:
            reached += 1
            check_goal(goal, targets, solver)
    assert reached >= 7


def test_an_unreachable_target_is_an_answer_with_its_residual_and_the_nearest_configuration(solver):
    start = ready_configuration(ROBOT, CONFIG)
    far = np.array([2.5, 0.3, 1.0])  # 2.5 m ahead of the base: beyond any reach with the torso bent
    goal = solver.solve(start, [HandTarget("left_arm", far)])
    assert not goal.reached
    assert goal.q is not None and goal.position_error["left_arm"] > 1.0
    assert f"left_arm unreachable by {goal.position_error['left_arm'] * 1e3:.0f} mm" in goal.message
    # the nearest configuration found still holds every limit
    assert solver.exact.closest(goal.q)[0] >= CONFIG.ik.collision_margin - 1e-3


def test_a_spent_time_budget_still_answers_from_the_current_configuration(solver):
    """The budget is checked between starts, and the first one always runs: with none left (the first call of a
    planner under load spent it drawing the seed bank) the answer is the current configuration's descent, not a
    crash."""
    start = ready_configuration(ROBOT, CONFIG)
    target = HandTarget("left_arm", ROBOT.frame_pose(start, GRIPPER_FRAMES["left_arm"]).translation + [0.05, 0, 0])
    budget, solver.time_budget = solver.time_budget, 0.0
    try:
        goal = solver.solve(start, [target])
    finally:
        solver.time_budget = budget
    assert goal.attempts == 1 and goal.q is not None
    assert goal.reached or "timed out after" in goal.message


def test_ipopt_reaches_a_target_too(solver):
    ipopt = GoalSolver(ROBOT, CONFIG, solver="ipopt", rng_seed=0, time_budget=20.0)  # (its first call builds it)
    start = ready_configuration(ROBOT, CONFIG)
    pose = ROBOT.frame_pose(start, GRIPPER_FRAMES["right_arm"])
    targets = [HandTarget("right_arm", pose.translation + [0.06, -0.04, 0.03])]
    for each in (ipopt, solver):
        goal = each.solve(start, targets)
        assert goal.reached, goal.message
        check_goal(goal, targets, each)


def test_malformed_targets_are_refused_with_what_was_wrong(solver):
    with pytest.raises(ValueError, match="left_arm target position must be 3 finite values"):
        HandTarget("left_arm", [0.3, np.nan, 1.0])
    with pytest.raises(ValueError, match="must be a 3 × 3 rotation matrix"):
        HandTarget("left_arm", [0.3, 0.2, 1.0], np.ones((3, 3)))
    with pytest.raises(ValueError, match="arm 'torso'"):
        HandTarget("torso", [0.3, 0.2, 1.0])
    start = ready_configuration(ROBOT, CONFIG)
    with pytest.raises(ValueError, match="two targets for one arm"):
        solver.solve(start, [HandTarget("left_arm", [0.3, 0.2, 1.0]), HandTarget("left_arm", [0.3, 0.2, 1.1])])
    with pytest.raises(ValueError, match="solver 'newton'"):
        GoalSolver(ROBOT, CONFIG, solver="newton")


@pytest.mark.parametrize("kind", ["sqp", "ipopt"])
def test_with_the_base_free_a_target_beyond_reach_is_reached_and_the_base_displacement_reported(solver, kind):
    """Both hands of a holdable configuration, seen from a base 0.9 m back, 0.3 m aside and turned 0.5 rad: from
    where the base is they are out of reach; with the base's pose free they are reached, and the reported base
    displacement composed with the configuration's forward kinematics (Pinocchio) puts the hands on the targets."""
    each = solver if kind == "sqp" else GoalSolver(ROBOT, CONFIG, solver="ipopt", rng_seed=0, time_budget=30.0)
    sampler = HoldableSampler(ROBOT, CONFIG, solver.exact)
    start = ready_configuration(ROBOT, CONFIG)
    poses = ROBOT.frame_poses(sampler.draw(np.random.default_rng(2), start), list(GRIPPER_FRAMES.values()))
    shift = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, 0.5), np.array([0.9, 0.3, 0.0]))
    targets = [HandTarget(arm, (shift * poses[GRIPPER_FRAMES[arm]]).translation,
                          (shift * poses[GRIPPER_FRAMES[arm]]).rotation) for arm in ARMS]
    fixed = each.solve(start, targets)
    assert not fixed.reached and "unreachable by" in fixed.message
    assert np.all(fixed.base == 0.0)
    goal = each.solve(start, targets, move_base=True)
    assert goal.reached, goal.message
    check_goal(goal, targets, each)
    assert np.linalg.norm(goal.base[:2]) > 0.3, goal.base  # the base, not a stretch, makes up the distance
