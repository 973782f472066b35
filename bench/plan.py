"""Goal configurations for hand targets: the live IK alone against the goal solver, per solver.

Run: ``.venv/bin/python bench/plan.py [--targets 40] [--seed 0] [--no-compile] [--baseline] [--move] [--base]``.

The targets are the gripper poses (full poses, in ``base_link``) of random *holdable* configurations
(:class:`r1_wbc.planning.sampling.HoldableSampler`: static loads within 65 % of the torso's and 85 % of the arms'
torque limits, the centre of mass within 10 cm of the ready pose's, 3 cm clear of self-collision), half of them
drawn as they come and half hard: a hand behind the ready pose's by 25 cm, the hands crossed (the left one right
of the right one), a hand 30 cm below the ready pose's, or an arm joint within 0.15 rad of its range's end.
Targets alternate between one hand and both; every one starts from the ready pose.

- **live IK alone**: the controller's QP IK (:class:`r1_wbc.control.ik.WholeBodyIK`, placo) stepped at the
  control rate from the ready pose for up to 8 s of ticks, as the controller would follow a target sent once;
  reached when within 3 mm and 1.5° (in-process: no trajectory smoothing, no torque refusal).
- **goal solver**: :class:`r1_wbc.planning.goal.GoalSolver` with each solver (SQP with DAQP, SQP with OSQP,
  IPOPT); reached means a configuration within 3 mm and 1.5° that coal finds clear by the margin, inside the joint
  ranges and the torque shares. Each solver solves one target first (its build, and the compiled constraints
  loaded or built), then the timed set.
- **starts in turn** (``--baseline``): the first solver as it searched before 2026-12-24, beside it in the same run:
  six bank seeds and each start run to the SQP's iteration limit before the next (``seeds=6,
  first_iterations=60``), where the default gives every start 15 iterations first and goes on with the promising
  ones (:meth:`r1_wbc.planning.goal.GoalSolver.solve`). Its evaluations column counts the residual and constraint
  evaluations per target (the SQP's linearisations, line searches included): a measure the machine's speed does
  not change.
- **routed** (``--move``): the first solver asked for a path clear of self-contact as well (``route``: via
  configurations where the straight joint path runs into the robot, :mod:`r1_wbc.planning.route`); its time
  includes the route's search.
- **plan-then-move** (``--move``): each routed goal of the first solver executed as the controller executes a
  planned move (:class:`r1_wbc.control.commands.PlannedMove`, through its vias) in the deterministic in-process rig
  (``tests/rig.py``: the supervised tick in closed loop with the MuJoCo plant, from its start pose); reached when the
  *plant's* gripper links are within 3 mm and 1.5° once every group holds, and its joints never lagged more than
  :data:`MAX_LAG` behind the commands on the way (a torso that sags under a load beyond its torque limit does not
  follow the path that was checked). The time column is then the move's duration.
- **base free** (``--base``): the same targets seen from a base displaced by a random planar shift (0.4–1.0 m,
  yaw ±0.6 rad), out of the arms' reach from where the base is; the first solver with the base fixed (the
  baseline) and with its pose free (``move_base``), reached when the hands are, seen from where the base stood.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from rig import Rig  # noqa: E402

from r1_wbc.control.commands import PlannedMove, PoseTarget  # noqa: E402
from r1_wbc.control.controller import Mode  # noqa: E402
from r1_wbc.control.ik import WholeBodyIK  # noqa: E402
from r1_wbc.planning.goal import GoalSolver, HandTarget  # noqa: E402
from r1_wbc.planning.sampling import HoldableSampler, ready_configuration  # noqa: E402
from r1_wbc.robot.config import load_config  # noqa: E402
from r1_wbc.robot.model import ARMS, GRIPPER_FRAMES, MOTOR_GROUPS, RobotModel  # noqa: E402

REACH, TURN = 0.003, np.radians(1.5)
IK_SECONDS = 8.0
MAX_LAG = 0.1  # rad: a plant further behind its commanded joints on the way did not follow the planned path
KINDS = ("any", "behind", "crossed", "low", "near a limit")


def hard_predicate(kind: str, robot: RobotModel, config, ready: dict[str, pin.SE3]):
    """``accept(q)`` of the ``kind`` of hard target (see the module docstring)."""
    frames = GRIPPER_FRAMES

    def hands(q):
        return robot.frame_poses(q, list(frames.values()))

    if kind == "behind":
        return lambda q: any(hands(q)[frames[a]].translation[0] < ready[a].translation[0] - 0.25 for a in ARMS)
    if kind == "crossed":
        return lambda q: (lambda p: p[frames["left_arm"]].translation[1] < p[frames["right_arm"]].translation[1])(
            hands(q))
    if kind == "low":
        return lambda q: any(hands(q)[frames[a]].translation[2] < ready[a].translation[2] - 0.30 for a in ARMS)
    if kind == "near a limit":
        def near(q):
            for arm in ARMS:
                section, positions = config.group(arm), robot.get_group(q, arm)
                if np.any(np.minimum(positions - section.array("position_lower"),
                                     section.array("position_upper") - positions) < 0.15):
                    return True
            return False
        return near
    return None


def drawn_targets(robot: RobotModel, config, sampler: HoldableSampler, count: int, seed: int):
    """The ready configuration and ``count`` cases ``(kind, q, targets)``: the holdable configuration ``q`` drawn
    for each and the hand targets taken from it."""
    rng = np.random.default_rng(seed)
    start = ready_configuration(robot, config)
    ready = {arm: robot.frame_pose(start, GRIPPER_FRAMES[arm]) for arm in ARMS}
    cases = []
    for k in range(count):
        kind = "any" if k % 2 == 0 else KINDS[1 + (k // 2) % 4]
        q = sampler.draw(rng, start, hard_predicate(kind, robot, config, ready))
        poses = robot.frame_poses(q, list(GRIPPER_FRAMES.values()))
        arms = ARMS if k % 4 in (1, 2) else (ARMS[k % 2],)
        targets = [HandTarget(arm, poses[GRIPPER_FRAMES[arm]].translation, poses[GRIPPER_FRAMES[arm]].rotation)
                   for arm in arms]
        cases.append((kind, q, targets))
    return start, cases


def target_set(robot: RobotModel, config, sampler: HoldableSampler, count: int, seed: int):
    start, cases = drawn_targets(robot, config, sampler, count, seed)
    return start, [(kind, targets) for kind, _q, targets in cases]


def live_ik(robot: RobotModel, config, start: np.ndarray, targets: list[HandTarget]) -> tuple[bool, float]:
    """Whether the live IK reaches ``targets`` within :data:`IK_SECONDS` of ticks, and the compute time (s)."""
    dt = 1.0 / config.control_rate_hz
    ik = WholeBodyIK(robot, config, dt)
    ik.reset({group: robot.get_group(start, group) for group in MOTOR_GROUPS})
    for target in targets:
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = target.rotation, target.position
        ik.set_hand_target(target.arm, pose)
    positions = {group: robot.get_group(start, group) for group in MOTOR_GROUPS}
    velocities = {group: np.zeros_like(value) for group, value in positions.items()}
    began = time.perf_counter()
    for _ in range(int(IK_SECONDS / dt)):
        try:
            solved = ik.step(velocities=velocities)  # each group's last step, as the controller gives it
        except RuntimeError:  # an infeasible QP: the controller stops the IK's motion there
            return False, time.perf_counter() - began
        velocities = {group: (solved[group] - positions[group]) / dt for group in MOTOR_GROUPS}
        positions = solved
        errors = [ik.hand_error(target.arm) for target in targets]
        if all(p <= REACH and o <= TURN for p, o in errors):
            return True, time.perf_counter() - began
    return False, time.perf_counter() - began


def plan_then_move(robot: RobotModel, goal, targets: list[HandTarget]) -> tuple[bool, float]:
    """Whether the rig's plant reaches ``targets`` through the planned move to ``goal``'s configuration, and the
    move's duration (s; its refusal counts as not reached)."""
    rig = Rig()
    rig.tick(20)
    poses = []
    for target in targets:
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = target.rotation, target.position
        poses.append(PoseTarget(target.arm, pose, False))
    vias = tuple({g: robot.get_group(via, g) for g in MOTOR_GROUPS} for via in goal.vias)
    outcome = rig.command(PlannedMove({g: robot.get_group(goal.q, g) for g in MOTOR_GROUPS}, tuple(poses), vias=vias))
    if not outcome.accepted:
        print(f"  refused: {outcome.message}")
        return False, 0.0
    began = rig.now
    lag = 0.0  # rad: the plant's largest lag behind the commanded positions on the way
    for _ in range(round(30.0 / rig.period)):
        rig.tick()
        lag = max(lag, max(float(np.abs(rig.controller.q_c[g] - rig.plant.joint_feedback(g, 0.0).position).max())
                           for g in MOTOR_GROUPS))
        if all(rig.controller.modes[g] == Mode.HOLD for g in MOTOR_GROUPS):
            break
    duration = rig.now - began
    rig.tick(round(0.5 / rig.period))  # settled on the plant
    for target in targets:
        position, rotation = rig.plant.body_pose(GRIPPER_FRAMES[target.arm])
        error = (np.linalg.norm(position - target.position), np.linalg.norm(pin.log3(target.rotation.T @ rotation)))
        if error[0] > REACH or error[1] > TURN:
            print(f"  {target.arm} missed by {error[0] * 1e3:.1f} mm, {np.degrees(error[1]):.2f}° "
                  f"({', '.join(f'{g} {m.value}' for g, m in rig.controller.modes.items())})")
            return False, duration
    if rig.violations:
        print(f"  invariant violations: {rig.violations[:3]}")
    if lag > MAX_LAG:
        print(f"  the plant lagged {lag:.2f} rad behind the commands on the way")
    return not rig.violations and lag <= MAX_LAG, duration


def base_rows(solver: GoalSolver, start: np.ndarray, cases, seed: int) -> list:
    """The ``--base`` rows: ``cases``' targets shifted by a random planar base displacement, solved with the base
    fixed and with it free."""
    rng = np.random.default_rng(seed + 1)
    shifted = []
    for kind, targets in cases:
        distance, heading, yaw = rng.uniform(0.4, 1.0), rng.uniform(-np.pi, np.pi), rng.uniform(-0.6, 0.6)
        shift = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), distance * np.array([np.cos(heading), np.sin(heading), 0]))
        shifted.append((kind, [HandTarget(t.arm, shift.act(t.position),
                                          None if t.rotation is None else shift.rotation @ t.rotation)
                               for t in targets]))
    rows = []
    for label, move_base in (("base fixed", False), ("base free", True)):
        goals = [solver.solve(start, targets, move_base=move_base) for _, targets in shifted]
        rows.append((label, [g.reached for g in goals], np.array([g.solve_time for g in goals]),
                     [kind for kind, _ in shifted], None))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", type=int, default=40, help="targets in the set (default 40)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the target set (default 0)")
    parser.add_argument("--no-compile", action="store_true",
                        help="evaluate the constraints in CasADi's virtual machine (no C compiler needed)")
    parser.add_argument("--solvers", nargs="+", default=["sqp/daqp", "sqp/osqp", "ipopt"],
                        help="solver/qp solver pairs to measure (default: sqp/daqp sqp/osqp ipopt)")
    parser.add_argument("--baseline", action="store_true",
                        help="also the first solver with its starts in turn (seeds=6, first_iterations=60: the search "
                             "before 2026-12-24) in the same run")
    parser.add_argument("--move", action="store_true",
                        help="also execute the first solver's goals as planned moves in the in-process rig")
    parser.add_argument("--base", action="store_true",
                        help="also the targets seen from a displaced base: the first solver with the base fixed and "
                             "with its pose free")
    args = parser.parse_args()
    robot, config = RobotModel(), load_config()
    reference = GoalSolver(robot, config)
    sampler = HoldableSampler(robot, config, reference.exact)
    start, cases = target_set(robot, config, sampler, args.targets, args.seed)
    kinds = {kind: sum(1 for k, _ in cases if k == kind) for kind in KINDS}
    print(f"plan bench: {len(cases)} targets (seed {args.seed}; "
          + ", ".join(f"{kind} {n}" for kind, n in kinds.items()) + f"); reached = within {REACH * 1e3:g} mm and "
          f"{np.degrees(TURN):g}°, clear of self-collision, inside the ranges and torque shares")
    rows = []
    outcomes = [live_ik(robot, config, start, targets) for _, targets in cases]
    rows.append(("live IK alone", [o[0] for o in outcomes], None, [kind for kind, _ in cases], None))
    for name in args.solvers:
        solver_name, _, qp_solver = name.partition("/")
        solver = GoalSolver(robot, config, solver=solver_name, qp_solver=qp_solver or "daqp")
        if not args.no_compile and solver_name == "sqp":
            solver.compile()
        variants = [(name, solver)]
        if args.baseline and name == args.solvers[0]:
            turns = GoalSolver(robot, config, solver=solver_name, qp_solver=qp_solver or "daqp", seeds=6,
                               first_iterations=60)
            if not args.no_compile and solver_name == "sqp":
                turns.compile()
            variants.append((f"{name} in turn", turns))
        for label, variant in variants:
            variant.solve(start, cases[0][1])  # build and warm up
            goals, evaluations = [], []
            for _, targets in cases:
                before = variant.sqp.evaluations
                goals.append(variant.solve(start, targets))
                evaluations.append(variant.sqp.evaluations - before)
            rows.append((label, [g.reached for g in goals], np.array([g.solve_time for g in goals]),
                         [kind for kind, _ in cases], np.array(evaluations) if solver_name == "sqp" else None))
        if args.move and name == args.solvers[0]:
            routed = [solver.solve(start, targets, route=True) for _, targets in cases]
            rows.append((f"{name} routed", [g.reached for g in routed], np.array([g.solve_time for g in routed]),
                         [kind for kind, _ in cases], None))
            for goal in routed:
                if not goal.reached:
                    print(f"  not routed: {goal.message}")
            moved = [plan_then_move(robot, goal, targets) if goal.reached else (False, 0.0)
                     for goal, (_, targets) in zip(routed, cases)]
            move_row = ("plan-then-move", [m[0] for m in moved], np.array([m[1] for m in moved]),
                        [kind for kind, _ in cases], None)
        if args.base and name == args.solvers[0]:
            rows += base_rows(solver, start, cases, args.seed)
    if args.move:
        rows.append(move_row)
    print(f"{'method':<20} {'reached':>9} " + " ".join(f"{kind:>12}" for kind in KINDS)
          + f" {'p50_ms':>8} {'p90_ms':>8} {'p99_ms':>8} {'max_ms':>8} {'evals_p50':>9} {'evals_p99':>9}")
    for name, reached, times, labels, evaluations in rows:
        per_kind = [f"{sum(r for r, k in zip(reached, labels) if k == kind)}/{kinds[kind]}" for kind in KINDS]
        timing = (" ".join(f"{v:8.1f}" for v in np.percentile(times * 1e3, [50, 90, 99, 100]))
                  if times is not None else " ".join(f"{'-':>8}" for _ in range(4)))
        counts = (" ".join(f"{v:9.0f}" for v in np.percentile(evaluations, [50, 99]))
                  if evaluations is not None else " ".join(f"{'-':>9}" for _ in range(2)))
        print(f"{name:<20} {sum(reached):>4}/{len(reached):<4} " + " ".join(f"{p:>12}" for p in per_kind)
              + f" {timing} {counts}")
    constraints = ("in CasADi's virtual machine" if args.no_compile
                   else "compiled (bench compiles them once per machine, then loads them from the cache)")
    print("times: planning only, per target over all its starts (the live IK's row has none: it runs at the control "
          f"rate; plan-then-move's is the move's duration, in ms); constraints {constraints}; evals: the SQP's "
          "residual and constraint evaluations per target (line searches included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
