"""Whole-body goal configurations for hand targets: a nonlinear program over the torso and both arms.

For hand targets ``(p*_h, R*_h)`` in ``base_link`` (a full pose, or a position only), the solver finds the torso and
arm joints ``x`` (16 rad, the model's order) that minimise

    Σ_h  w_p·‖p_h(x) − p*_h‖² + w_R·(3 − tr(R*_hᵀ·R_h(x)))  +  w_c·‖x − x_ready‖² + w_n·‖x − x_now‖²

(``3 − tr(R*ᵀR) = 2·(1 − cos θ) ≈ θ²`` for the angle ``θ`` between the orientations), subject to

- the configured operational joint ranges (``position_lower`` .. ``position_upper`` of each group);
- static torques within the live IK's shares of the configured torque limits: ``|g_j(x)| ≤ ι·s·τ_max,j`` with
  ``s = ik.torso_static_torque_share`` or ``ik.arm_static_torque_share`` and ``ι`` :data:`GOAL_TORQUE_INSET`,
  hand payloads included;
- self-collision clearances of the IK's listed pairs, and of the two arms against each other, above
  ``ik.collision_margin`` (smooth covers: :mod:`r1_wbc.planning.clearance`).

With ``move_base``, the base's planar pose ``b = (x, y, ψ)`` relative to where it is joins ``x``: a hand's pose is
then ``T(b)·T_h(x)`` (``T(b)``: the rotation ψ about z and the translation (x, y, 0)), and
``w_b·(x² + y²) + w_ψ·ψ²`` joins the cost; the torques and clearances do not depend on it (a level floor).

The kinematics and gravity are CasADi expressions generated from our URDF (:mod:`r1_wbc.planning.symbolic`).
The pose error is a cost, not a constraint, so that an unreachable target still gives the nearest configuration and
its residual. The solver is IPOPT (interior point) or a Gauss–Newton SQP whose QPs go to DAQP or OSQP through
qpsolvers (:mod:`r1_wbc.planning.sqp`); it starts from the current configuration, then the ready pose, then random
configurations, and keeps the best solution that reaches the targets (``reach_tolerance`` m and
``orientation_tolerance`` rad) and is clear of self-collision by coal's exact distances. With the SQP every start
first gets a few iterations (:data:`FIRST_ITERATIONS`); those cut short go on afterwards, lowest cost first, if
their cost is below :data:`PROMISING_COST`, and where nothing reaches, the best is finished so that the residual
answered is a converged one.
A failure is an answer that says why: the residual of the best solution, self-collision at every solution, or the
time budget spent.

With ``route``, a goal that is reached also gets the via configurations of a joint path to it that keeps clear of
self-contact and of poses beyond the torque shares (:mod:`r1_wbc.planning.route`); a goal with no such path found
is not reached, and the answer says where the straight path is obstructed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from r1_wbc.control.dynamics import RigidBodyDynamics
from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.planning.clearance import Clearances
from r1_wbc.planning.compiled import compile_function
from r1_wbc.planning.route import Obstruction, Router
from r1_wbc.planning.sampling import HoldableSampler
from r1_wbc.planning.sqp import ITERATION_LIMIT, GaussNewtonSQP
from r1_wbc.planning.symbolic import PointMass, SymbolicModel
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import ARMS, BASE_FRAME, GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, REPO_ROOT, RobotModel

SOLVERS = ("ipopt", "sqp")
POSITION_WEIGHT = 1e4     # per m²: 1 mm of error costs 0.01
ORIENTATION_WEIGHT = 1e2  # per rad² (small angles): 1° costs 0.03
COMFORT_WEIGHT = 1e-3     # per rad² from the ready pose
NEAR_WEIGHT = 1e-3        # per rad² from the current configuration
RANGE_INSET = 1e-3        # rad kept inside the operational ranges (the guard clips at them)
BASE_WEIGHT = 1.0         # per m² of base displacement: 10 cm costs as much as 1 mm of hand error
BASE_YAW_WEIGHT = 1.0     # per rad² of base rotation
BASE_RANGE = 3.0          # m the base may be moved by in x and y (its yaw: ±π)
# Goals keep their static loads this far inside the shares: a goal on the edge of the arms' 90 % made the next joint
# move of the torso (to ready, the arms where they were) ask 18.1 Nm of an arm joint whose 90 % is 18.0, and the
# controller refused it.
GOAL_TORQUE_INSET = 0.97
FIRST_ITERATIONS = 15     # SQP iterations each start gets before any goes on (see GoalSolver.solve)
PROMISING_COST = 1.0      # a start cut short goes on only below this cost (1 cm of hand error costs 1)
ROUTE_BUDGET_FLOOR = 0.2  # s a route's search gets even when the goal's search spent the time budget
ARM_LINKS = ("arm_link3", "arm_link4", "arm_link5", "gripper_link")  # checked against the other arm's


@dataclass(frozen=True)
class HandTarget:
    """A target of ``arm``'s gripper link in ``base_link``: ``position`` (m) and ``rotation`` (3 × 3; None: the
    position only)."""

    arm: str
    position: np.ndarray
    rotation: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.arm not in ARMS:
            raise ValueError(f"arm {self.arm!r}: expected one of {', '.join(ARMS)}")
        position = np.asarray(self.position, float)
        if position.shape != (3,) or not np.isfinite(position).all():
            raise ValueError(f"{self.arm} target position must be 3 finite values (m), got {self.position!r}")
        object.__setattr__(self, "position", position)
        if self.rotation is not None:
            rotation = np.asarray(self.rotation, float)
            if rotation.shape != (3, 3) or not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6):
                raise ValueError(f"{self.arm} target rotation must be a 3 × 3 rotation matrix")
            object.__setattr__(self, "rotation", rotation)


@dataclass(frozen=True)
class Goal:
    """The solver's answer. ``q``: the best configuration found (the model's ``nq``; None if no solve converged to
    anything); ``reached``: it reaches every target and is clear of self-collision; per arm the position error (m)
    and orientation error (rad); ``clearance``: coal's smallest distance (m) between the checked pairs and that
    pair; ``torque_share``: the largest static torque as a share of its joint's limit; ``message``: what happened,
    in words; ``solve_time`` (s) over ``attempts`` starts; ``base``: where the base would stand, relative to where it
    is (zeros unless the base was allowed to move); ``vias``: the configurations (the model's ``nq``) a move to
    ``q`` passes through, in order, to keep clear of self-contact (asked for with ``route``)."""

    reached: bool
    q: np.ndarray | None
    position_error: dict[str, float]
    orientation_error: dict[str, float]
    clearance: float
    clearance_pair: str
    torque_share: float
    message: str
    solver: str
    solve_time: float
    attempts: int
    cost: float = field(default=float("inf"))
    base: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (x m, y m, yaw rad): the base displacement
    vias: tuple[np.ndarray, ...] = ()


@dataclass
class _Program:
    """One problem (per set of target arms and kinds): ``solve(x0, q_now, parameters, lower, upper, iterations)
    → (x, cost, finished)`` within the bounds ``lower ≤ x ≤ upper``, in at most ``iterations`` SQP iterations where
    given (IPOPT ignores it); ``finished`` is False where the iterations ran out, and solving again from ``x`` goes
    on from there."""

    solve: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int | None],
                    tuple[np.ndarray, float, bool]]


class GoalSolver:
    """Goal configurations of the torso and arms for hand targets (see the module docstring).

    ``solver``: ``"ipopt"`` or ``"sqp"`` (:class:`r1_wbc.planning.sqp.GaussNewtonSQP`, OSQP for its QPs).
    ``time_budget`` (s) bounds one :meth:`solve` over all its starts; ``seeds`` is the number of starts after the
    current and ready configurations, taken from a bank of ``bank_size`` random holdable configurations (drawn
    once, ``rng_seed``) as those whose hands lie nearest the targets. With the SQP each start first gets
    ``first_iterations`` iterations; the starts cut short that look promising go on afterwards (see :meth:`solve`;
    the SQP's iteration limit, 60, makes it one whole start after another)."""

    def __init__(self, robot: RobotModel, config: R1Config, solver: str = "sqp", time_budget: float = 2.0,
                 seeds: int = 8, bank_size: int = 400, reach_tolerance: float = 0.003,
                 orientation_tolerance: float = np.radians(1.5), rng_seed: int = 0, qp_solver: str = "daqp",
                 first_iterations: int = FIRST_ITERATIONS) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver {solver!r}: expected one of {', '.join(SOLVERS)}")
        self.robot, self.config, self.solver_name, self.qp_solver = robot, config, solver, qp_solver
        if first_iterations < 1:
            raise ValueError(f"first_iterations {first_iterations}: expected at least 1")
        self.time_budget, self.seeds, self.first_iterations = time_budget, seeds, first_iterations
        self.reach_tolerance, self.orientation_tolerance = reach_tolerance, orientation_tolerance
        model = robot.model
        self.index = np.concatenate([robot.q_index[group] for group in MOTOR_GROUPS])
        sizes = np.cumsum([0] + [robot.group_size(group) for group in MOTOR_GROUPS])
        self._slices = {group: slice(sizes[k], sizes[k + 1]) for k, group in enumerate(MOTOR_GROUPS)}  # of x
        self.lower = np.concatenate([config.group(g).array("position_lower") for g in MOTOR_GROUPS]) + RANGE_INSET
        self.upper = np.concatenate([config.group(g).array("position_upper") for g in MOTOR_GROUPS]) - RANGE_INSET
        self.torque_index = np.concatenate([robot.v_index[group] for group in MOTOR_GROUPS])
        self.torque_limit = np.concatenate([config.group(g).array("torque") for g in MOTOR_GROUPS])
        self.torque_bound = np.concatenate([GOAL_TORQUE_INSET * config.ik.static_torque_share(g)
                                            * config.group(g).array("torque")
                                            for g in MOTOR_GROUPS])
        self.ready = np.concatenate([np.asarray(config.ready_pose[g], float) for g in MOTOR_GROUPS])
        payloads = [PointMass(GRIPPER_FRAMES[arm], p.mass, tuple(p.com)) for arm, p in config.payloads.items()]
        self.symbolic = SymbolicModel(robot, payloads)
        pairs_file = Path(config.ik.collision_pairs)
        pairs_file = pairs_file if pairs_file.is_absolute() else REPO_ROOT / pairs_file
        listed = [tuple(pair) for pair in json.loads(pairs_file.read_text())]
        between_arms = [(f"left_{a}", f"right_{b}") for a in ARM_LINKS for b in ARM_LINKS]
        self.exact = SelfCollisions(robot, listed + between_arms)
        self.pairs = self.exact.pairs
        self.clearances = Clearances(robot, self.pairs)
        self.margin = config.ik.collision_margin
        self._programs: dict[tuple, _Program] = {}
        self.constraints, self.lbg, self.ubg = self._build_constraints()
        self.sqp = GaussNewtonSQP(qp_solver=qp_solver)
        self._frames = {arm: GRIPPER_FRAMES[arm] for arm in ARMS}
        self._data = model.createData()
        self._bank_size, self._rng_seed = bank_size, rng_seed
        self._bank: tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]] | None = None
        self._router: Router | None = None

    # --- building ----------------------------------------------------------------------------------------------

    def _configuration(self, x: ca.SX, q_fixed: ca.SX) -> ca.SX:
        """The model configuration: ``q_fixed`` with the torso and arm joints replaced by ``x``."""
        q = ca.SX(q_fixed)
        for k, i in enumerate(self.index):
            q[int(i)] = x[k]
        return q

    def _build_constraints(self) -> tuple[ca.Function, np.ndarray, np.ndarray]:
        """``constraints(x, q_fixed) → (g, ∂g/∂x)``: the static torques of the torso and arms, then the
        clearance of each pair; and the bounds of ``g``. The same for every target."""
        x, q_fixed = ca.SX.sym("x", len(self.index)), ca.SX.sym("q", self.robot.model.nq)
        g = self.constraints_expression(x, q_fixed, self.symbolic.joint_placements(self._configuration(x, q_fixed)))
        clearances = g.shape[0] - len(self.torque_index)
        lbg = np.concatenate([-self.torque_bound, np.full(clearances, self.margin)])
        ubg = np.concatenate([self.torque_bound, np.full(clearances, np.inf)])
        return ca.Function("goal_constraints", [x, q_fixed], [g, ca.jacobian(g, x)]), lbg, ubg

    def compile(self) -> None:
        """Swap in the constraints compiled to machine code (:mod:`r1_wbc.planning.compiled`: tens of seconds the
        first time on a machine, then loaded from its cache); the SQP's iterations get several times faster."""
        self.constraints = compile_function(self.constraints)
        self._router = None  # built again over the compiled constraints

    def _program(self, signature: tuple[tuple[str, bool], ...], move_base: bool) -> _Program:
        """The problem for targets of these ``(arm, with orientation)``, with the base's pose as variables or not,
        built once."""
        if (signature, move_base) in self._programs:
            return self._programs[(signature, move_base)]
        model = self.robot.model
        joints = len(self.index)
        z = ca.SX.sym("z", joints + (3 if move_base else 0))  # the joints x, then the base's (x, y, yaw)
        x = z[:joints]
        q_fixed = ca.SX.sym("q", model.nq)  # the joints that do not move (wheels, steering, fingers) and x's slots
        targets = ca.SX.sym("targets", 12 * len(signature))
        x_now = ca.SX.sym("x_now", joints)
        q = self._configuration(x, q_fixed)
        placements = self.symbolic.joint_placements(q)
        residuals = [np.sqrt(COMFORT_WEIGHT) * (x - self.ready), np.sqrt(NEAR_WEIGHT) * (x - x_now)]
        if move_base:
            yaw = z[joints + 2]
            cosine, sine = ca.cos(yaw), ca.sin(yaw)
            base_rotation = ca.vertcat(ca.horzcat(cosine, -sine, 0), ca.horzcat(sine, cosine, 0), ca.horzcat(0, 0, 1))
            base_position = ca.vertcat(z[joints], z[joints + 1], 0)
            residuals += [np.sqrt(BASE_WEIGHT) * z[joints:joints + 2], np.sqrt(BASE_YAW_WEIGHT) * yaw]
        for k, (arm, oriented) in enumerate(signature):
            rotation, position = self.symbolic.frame_pose(q, self._frames[arm], placements)
            if move_base:
                rotation, position = base_rotation @ rotation, base_rotation @ position + base_position
            residuals.append(np.sqrt(POSITION_WEIGHT) * (position - targets[12 * k: 12 * k + 3]))
            if oriented:  # ‖R − R*‖²_F = 2·(3 − tr(R*ᵀR))
                goal_rotation = ca.reshape(targets[12 * k + 3: 12 * k + 12], 3, 3)
                residuals.append(np.sqrt(ORIENTATION_WEIGHT / 2.0) * ca.vec(rotation - goal_rotation))
        residual = ca.vertcat(*residuals)
        lbg, ubg = self.lbg, self.ubg
        if self.solver_name == "ipopt":
            options = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 200,
                       "ipopt.tol": 1e-5, "ipopt.acceptable_tol": 1e-3, "ipopt.acceptable_iter": 5,
                       "ipopt.mu_strategy": "adaptive", "ipopt.max_cpu_time": self.time_budget,
                       "ipopt.hessian_approximation": "limited-memory"}
            g = self.constraints_expression(x, q_fixed, placements)
            problem = {"x": z, "p": ca.vertcat(q_fixed, targets, x_now), "f": ca.sumsqr(residual), "g": g}
            nlp = ca.nlpsol("goal", "ipopt", problem, options)

            def solve(x0: np.ndarray, q_now: np.ndarray, p: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      iterations: int | None = None) -> tuple[np.ndarray, float, bool]:
                result = nlp(x0=x0, p=np.concatenate([q_now, p]), lbx=lower, ubx=upper, lbg=lbg, ubg=ubg)
                return np.asarray(result["x"], float).ravel(), float(result["f"]), True
        else:
            residual_function = ca.Function("goal_residual", [z, ca.vertcat(q_fixed, targets, x_now)],
                                            [residual, ca.jacobian(residual, z)])
            base_columns = z.shape[0] - joints  # the constraints do not depend on the base's pose

            def solve(x0: np.ndarray, q_now: np.ndarray, p: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      iterations: int | None = None) -> tuple[np.ndarray, float, bool]:
                parameters = np.concatenate([q_now, p])

                def linearise(z_k: np.ndarray) -> tuple[np.ndarray, ...]:
                    r, jacobian = residual_function(z_k, parameters)
                    g, constraint_jacobian = self.constraints(z_k[:joints], q_now)
                    constraint_jacobian = np.asarray(constraint_jacobian, float)
                    if base_columns:
                        constraint_jacobian = np.hstack([constraint_jacobian,
                                                         np.zeros((constraint_jacobian.shape[0], base_columns))])
                    return (np.asarray(r, float).ravel(), np.asarray(jacobian, float), np.asarray(g, float).ravel(),
                            constraint_jacobian)

                result = self.sqp.solve(linearise, x0, lower, upper, lbg, ubg, iterations)
                return result.x, result.cost, result.status != ITERATION_LIMIT
        program = _Program(solve)
        self._programs[(signature, move_base)] = program
        return program

    def constraints_expression(self, x: ca.SX, q_fixed: ca.SX, placements: list) -> ca.SX:
        """``g`` of :meth:`_build_constraints` as an expression (for IPOPT, which differentiates it again)."""
        torques = self.symbolic.gravity(self._configuration(x, q_fixed), placements)
        return ca.vertcat(torques[[int(i) for i in self.torque_index]], self.clearances.expressions(placements))

    # --- solving -----------------------------------------------------------------------------------------------

    def solve(self, q_now: np.ndarray, targets: Sequence[HandTarget], fixed_groups: Sequence[str] = (),
              move_base: bool = False, route: bool = False) -> Goal:
        """The best goal configuration for ``targets`` from the configuration ``q_now`` (the model's ``nq``); the
        motor groups in ``fixed_groups`` keep their joints of ``q_now`` (an arm that holds its pose while the
        other moves, a torso whose frame the targets are given in); with ``move_base`` the base's planar pose is a
        variable too (:attr:`Goal.base`), within :data:`BASE_RANGE`; with ``route`` a reached goal gets the vias
        of a path to it clear of self-contact and overload (:attr:`Goal.vias`), searched for in what is left of the time
        budget (and at most ``route.MAX_PROJECTIONS`` projections); a goal with no such path found gives way to the
        next start's."""
        if not targets:
            raise ValueError("no hand target given")
        unknown = [g for g in fixed_groups if g not in MOTOR_GROUPS]
        if unknown:
            raise ValueError(f"fixed groups {unknown}: expected some of {', '.join(MOTOR_GROUPS)}")
        arms = [t.arm for t in targets]
        if len(set(arms)) != len(arms):
            raise ValueError(f"two targets for one arm: {', '.join(arms)}")
        q_now = np.asarray(q_now, float)
        if q_now.shape != (self.robot.model.nq,) or not np.isfinite(q_now).all():
            raise ValueError(f"q_now must be {self.robot.model.nq} finite values")
        targets = sorted(targets, key=lambda t: ARMS.index(t.arm))
        signature = tuple((t.arm, t.rotation is not None) for t in targets)
        goal_values = np.concatenate([np.concatenate([t.position, (t.rotation if t.rotation is not None
                                                                   else np.eye(3)).ravel(order="F")])
                                      for t in targets])
        x_now = np.clip(q_now[self.index], self.lower, self.upper)
        parameters = np.concatenate([goal_values, x_now])
        lower, upper = self.lower.copy(), self.upper.copy()
        for group in fixed_groups:  # a fixed group's joints are bounded to where they are (inside the ranges)
            lower[self._slices[group]] = upper[self._slices[group]] = x_now[self._slices[group]]
        starts = [x_now] + ([self.ready] if np.abs(self.ready - x_now).max() > 1e-3 else [])
        starts += self._nearest_seeds(targets)  # (the first call draws the seed bank: see prepare())
        if move_base:  # each start with the base moved by the hands' mean distance to their targets (in x, y)
            lower = np.concatenate([lower, [-BASE_RANGE, -BASE_RANGE, -np.pi]])
            upper = np.concatenate([upper, [BASE_RANGE, BASE_RANGE, np.pi]])
            hands = self.robot.frame_poses(q_now, [self._frames[t.arm] for t in targets])
            shift = np.mean([t.position - hands[self._frames[t.arm]].translation for t in targets], axis=0)
            starts = [np.concatenate([x0, [shift[0], shift[1], 0.0]]) for x0 in starts]
        starts = [np.clip(x0, lower, upper) for x0 in starts]
        start = time.perf_counter()
        best: Goal | None = None
        attempts = 0
        unrouted: list[tuple[Goal, Obstruction]] = []  # goals reached that no clear path was found to
        unfinished: list[tuple[float, int, np.ndarray]] = []  # (cost, start, iterate) of the starts cut short
        best_iterate: np.ndarray | None = None  # where the best goal's start was cut short (None: it finished)

        def judged(candidate: Goal, iterate: np.ndarray | None) -> bool:
            """Route ``candidate`` where asked, keep it if better; whether the search is over."""
            nonlocal best, best_iterate
            if route and candidate.reached:
                joints = slice(0, len(self.index))
                left = self.time_budget - (time.perf_counter() - start)
                path = self.router.route(q_now, x_now, candidate.q[self.index], lower[joints], upper[joints],
                                         max(left, ROUTE_BUDGET_FLOOR))
                if not path.clear:
                    unrouted.append((candidate, path.obstruction))
                    return False
                candidate = replace(candidate, vias=tuple(self._with_joints(q_now, via) for via in path.vias))
            if best is None or _better(candidate, best):
                best, best_iterate = candidate, iterate
            return best.reached

        # Every start first gets ``first_iterations`` SQP iterations (most starts that reach do so within them); those
        # cut short go on afterwards, the lowest cost first, where their cost is below PROMISING_COST. A start that
        # runs into a local minimum away from the targets used to take up to the whole iteration limit before the
        # next start ran: the tail of the planning times (bench/plan.py: p99 0.34 s, now 0.15 s).
        kind = (signature, move_base)
        first = self.first_iterations if self.solver_name == "sqp" else None
        rest = max(self.sqp.max_iterations - self.first_iterations, 0)
        done = False
        for k, x0 in enumerate(starts):
            if attempts and time.perf_counter() - start > self.time_budget:  # the first start always runs
                break
            attempts += 1
            candidate, iterate = self._descend(q_now, x0, kind, parameters, targets, lower, upper, first)
            if rest and iterate is not None and not candidate.reached and candidate.cost < PROMISING_COST:
                unfinished.append((candidate.cost, k, iterate))
            if done := judged(candidate, iterate):
                break
        if not done:
            for _, _, iterate in sorted(unfinished, key=lambda entry: entry[:2]):
                if time.perf_counter() - start > self.time_budget:
                    break
                going_on = self._descend(q_now, iterate, kind, parameters, targets, lower, upper, rest)[0]
                if done := judged(going_on, None):
                    break
        if not done and rest and best_iterate is not None and time.perf_counter() - start <= self.time_budget:
            # Nothing reached: the answer's residual is that of a finished descent (a reachability answer's)
            judged(self._descend(q_now, best_iterate, kind, parameters, targets, lower, upper, rest)[0], None)
        elapsed = time.perf_counter() - start
        if unrouted and (best is None or not best.reached):  # the goals were there: the way to them was not
            best, obstruction = unrouted[0]
            message = (f"no joint path clear of self-contact and overload found to any of the {len(unrouted)} goals "
                       f"reached; the straight one to the first has {obstruction}")
            best = replace(best, reached=False)
        elif best.reached or attempts == len(starts):
            message = best.message
        else:
            message = f"timed out after {elapsed * 1e3:.0f} ms ({attempts} starts); best: {best.message}"
        return replace(best, message=message, solve_time=elapsed, attempts=attempts)

    @property
    def router(self) -> Router:
        """The router of planned moves around self-contact and overload, over this solver's constraints and seed
        bank (drawn at the first call)."""
        if self._router is None:
            dynamics = RigidBodyDynamics.from_config(self.robot, self.config)
            joints = [joint for group in MOTOR_GROUPS for joint in GROUP_JOINTS[group]]
            self._router = Router(self.exact, self.index, lambda q: dynamics.gravity(q)[self.torque_index], joints,
                                  self.torque_limit, self.constraints, self.lbg, self.ubg, self.sqp,
                                  self._seed_bank()[0])
        return self._router

    def _with_joints(self, q: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``q`` with the torso and arm joints ``x``."""
        q = np.array(q, float)
        q[self.index] = x
        return q

    def _descend(self, q_now: np.ndarray, x0: np.ndarray, kind: tuple[tuple[tuple[str, bool], ...], bool],
                 parameters: np.ndarray, targets: Sequence[HandTarget], lower: np.ndarray, upper: np.ndarray,
                 iterations: int | None = None) -> tuple[Goal, np.ndarray | None]:
        """One start: the program of ``kind`` (signature, move_base) solved from ``x0`` within the bounds (in at most
        ``iterations`` SQP iterations where given) and its solution judged; with the iterate to go on from where the
        iterations ran out (else None)."""
        z, cost, finished = self._program(*kind).solve(x0, q_now, parameters, lower, upper, iterations)
        z = np.clip(z, lower, upper)
        joints = len(self.index)
        goal = self._judge(q_now, z[:joints], targets, cost, z[joints:] if kind[1] else np.zeros(3))
        return goal, (None if finished else z)

    def prepare(self) -> None:
        """Draw the bank of seed configurations now (seconds; else the first :meth:`solve` with seeds does)."""
        if self.seeds:
            self._seed_bank()

    def _seed_bank(self) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Random configurations within the torque shares and the margin (``x`` rows), and each arm's gripper
        positions and rotations there; drawn at the first call."""
        if self._bank is None:
            sampler = HoldableSampler(self.robot, self.config, self.exact, self.config.ik.torso_static_torque_share,
                                      self.config.ik.arm_static_torque_share, com_radius=np.inf,
                                      clearance=self.margin)
            rng = np.random.default_rng(self._rng_seed)
            base = self.robot.neutral()
            rows = [sampler.draw(rng, base) for _ in range(self._bank_size)]
            poses = [self.robot.frame_poses(q, list(self._frames.values())) for q in rows]
            positions = {arm: np.array([p[frame].translation for p in poses]) for arm, frame in self._frames.items()}
            rotations = {arm: np.array([p[frame].rotation for p in poses]) for arm, frame in self._frames.items()}
            self._bank = (np.array([q[self.index] for q in rows]), positions, rotations)
        return self._bank

    def _nearest_seeds(self, targets: Sequence[HandTarget]) -> list[np.ndarray]:
        """The :attr:`seeds` bank configurations whose hands lie nearest ``targets``: position distance (m) plus
        0.1 m per radian of orientation, summed over the targets."""
        if self.seeds == 0:
            return []
        rows, positions, rotations = self._seed_bank()
        score = np.zeros(len(rows))
        for target in targets:
            score += np.linalg.norm(positions[target.arm] - target.position, axis=1)
            if target.rotation is not None:
                cosine = (np.einsum("nij,ij->n", rotations[target.arm], target.rotation) - 1.0) / 2.0
                score += 0.1 * np.arccos(np.clip(cosine, -1.0, 1.0))
        return [rows[i] for i in np.argsort(score)[:self.seeds]]

    def _judge(self, q_now: np.ndarray, x: np.ndarray, targets: Sequence[HandTarget], cost: float,
               base_move: np.ndarray) -> Goal:
        """The errors, exact clearance and torque share of the configuration with ``x`` on the base moved by
        ``base_move`` (x, y, yaw), and the verdict."""
        q = self._with_joints(q_now, x)
        model, data = self.robot.model, self._data
        pin.framesForwardKinematics(model, data, q)
        moved = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, float(base_move[2])),
                        np.array([base_move[0], base_move[1], 0.0]))
        base = data.oMf[model.getFrameId(BASE_FRAME)] * moved.inverse()  # the hands as seen from the base's start
        position_error, orientation_error = {}, {}
        for target in targets:
            pose = base.actInv(data.oMf[model.getFrameId(self._frames[target.arm])])
            position_error[target.arm] = float(np.linalg.norm(pose.translation - target.position))
            orientation_error[target.arm] = (float(np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)))
                                             if target.rotation is not None else 0.0)
        clearance, pair = self.exact.closest(q)
        torques = np.asarray(self.constraints(q[self.index], q)[0], float).ravel()[:len(self.torque_index)]
        torque_share = float(np.max(np.abs(torques) / self.torque_limit))
        far = {arm: e for arm, e in position_error.items() if e > self.reach_tolerance}
        turned = {arm: e for arm, e in orientation_error.items() if e > self.orientation_tolerance}
        if far or turned:
            words = [f"{arm} unreachable by {e * 1e3:.0f} mm" for arm, e in far.items()]
            words += [f"{arm} orientation off by {np.degrees(e):.1f}°" for arm, e in turned.items()]
            message = "; ".join(words)
        elif clearance < self.margin - 1e-3:
            message = f"self-collision: {pair} at {clearance * 1e3:.0f} mm (margin {self.margin * 1e3:.0f} mm)"
        elif np.any(np.abs(torques) > self.torque_bound + 1e-6):
            message = f"beyond the static torque share: {torque_share:.0%} of a limit"
        else:
            message = "reached"
        return Goal(message == "reached", q, position_error, orientation_error, clearance, pair, torque_share,
                    message, self.solver_name, 0.0, 1, cost, np.array(base_move, float))


def _better(candidate: Goal, best: Goal) -> bool:
    """Reached beats not reached; then the smaller largest position error; then the lower cost."""
    if candidate.reached != best.reached:
        return candidate.reached
    if candidate.reached:
        return candidate.cost < best.cost
    return max(candidate.position_error.values()) < max(best.position_error.values()) - 1e-6
