"""The controller's link to the planner: one-shot hand targets asked of ``/r1_wbc/check_reach``, answers made moves.

With ``planning.one_shot_targets`` and a planner serving ``/r1_wbc/check_reach`` (``r1-wbc planner``), the control
loop hands each tick's pose targets to :meth:`PlannerLink.route`. Those that :mod:`r1_wbc.planning.one_shot` calls
one-shot are asked of the planner, asynchronously (the loop never waits for it): the question holds the target, the
other hand's current target (so that its hand stays where it is), the commanded configuration to plan from, and the
groups that may not move (an arm without a target; the torso where a target is given in ``torso_link4``, which
moves with it). An answer that reaches becomes a :class:`~r1_wbc.control.commands.PlannedMove` of the groups that
move, in a later tick; one that does not is a refusal in the status ("left_arm pose target: planner: left_arm
unreachable by 120 mm ..."), and nothing moves. With no planner on the graph, or no answer within
``planning.timeout``, a target goes to the live IK, as without planning.

A :class:`HandsPlan` (the controller's ``/r1_wbc/plan_hands`` service) asks for given targets of one or both hands,
whatever ``planning.one_shot_targets`` says, and its reply future gets the outcome: the planned move's once it is
applied, or the refusal (no planner, no answer within ``planning.timeout``, not reachable). It replaces any one-shot
question pending for its arms.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass

import numpy as np
from r1_wbc_msgs.srv import CheckReach, PlanHands
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from r1_wbc.control.commands import (Command, CommandError, PlannedMove, PoseRequest, PoseTarget, in_base, pose_request,
                                     resolve)
from r1_wbc.control.controller import WholeBodyController
from r1_wbc.planning.one_shot import OneShotTargets, Route
from r1_wbc.robot.config import PlanningConfig
from r1_wbc.robot.model import ARMS, BASE_FRAME, GROUP_JOINTS, MOTOR_GROUPS, ODOM_FRAME, TORSO_FRAME, RobotModel
from r1_wbc.ros import codec
from r1_wbc.safety.tick import Outcome

SERVICE = "/r1_wbc/check_reach"
PLAN_HANDS = "/r1_wbc/plan_hands"
SIDE_FIELDS = {"left_arm": "left", "right_arm": "right"}
SPIN_TIMEOUT = 0.1  # s: the longest the plan_hands executor blocks, so that a close is seen within it


@dataclass(frozen=True)
class HandsPlan:
    """A plan asked for directly (``/r1_wbc/plan_hands``): hand targets of one or both arms, and the search's time
    budget (s; 0: ``planning.time_budget``)."""

    requests: tuple[PoseRequest, ...]
    time_budget: float = 0.0


@dataclass(frozen=True)
class _Call:
    """One question in flight: the planner's future, the hand targets it was asked for, by arm, the groups kept
    where they are, and for a :class:`HandsPlan` its reply future and when it was asked (s, monotonic)."""

    future: object
    targets: dict[str, PoseTarget]
    fixed: tuple[str, ...]
    reply: Future | None = None
    asked_at: float = 0.0


class PlannerLink:
    """See the module docstring. ``reject(reason)`` and ``warn(text)`` report to the node's status and log."""

    def __init__(self, node: Node, robot: RobotModel, config: PlanningConfig, reject: Callable[[str], None],
                 warn: Callable[[str], None]) -> None:
        self.robot, self.config = robot, config
        self.client = node.create_client(CheckReach, SERVICE)
        self.one_shot = OneShotTargets(config)
        self._reject, self._warn = reject, warn
        self._plans: list[_Call] = []  # HandsPlan questions in flight

    def state(self) -> str:
        """For the status: "off" (one-shot targets not planned, no plan asked), "no planner", "ready", or "planning
        <arms>" while questions are out."""
        arms = set(self.one_shot.pending) | {arm for call in self._plans for arm in call.targets}
        if arms:
            return "planning " + ", ".join(sorted(arms))
        if not self.config.one_shot_targets:
            return "off"
        return "ready" if self.client.service_is_ready() else "no planner"

    def route(self, commands: Sequence[Command], replies: Sequence[Future | None], now: float,
              controller: WholeBodyController, q: np.ndarray) -> tuple[list[Command], list[Future | None]]:
        """This tick's commands with the one-shot pose targets taken out (asked of the planner), and the planner's
        answers that arrived (as planned moves) and the questions given up (their targets) put in; ``q``: the
        measured configuration (frames other than base_link and torso_link4 are fixed at it)."""
        # (asked of the graph only in a tick that has a pose target: not at every tick of the loop)
        ready = (any(isinstance(c, (PoseRequest, HandsPlan)) for c in commands)
                 and self.client.service_is_ready())
        one_shot = ready and self.config.one_shot_targets
        kept: list[Command] = []
        kept_replies: list[Future | None] = []
        for command, reply in zip(commands, replies):
            if isinstance(command, HandsPlan):
                self._plan(command, reply, ready, now, controller, q)
                continue
            if isinstance(command, PoseRequest) and one_shot and command.frame != ODOM_FRAME:
                # (a target in odom goes to the live IK: it stays in the world while the base moves)
                route = self.one_shot.route(command, now, command.arm in controller.planned_targets,
                                            controller.hand_targets[command.arm] is not None)
                if route == Route.DROP:
                    continue
                if route == Route.PLAN:
                    self._ask(command, now, controller, q)
                    continue
            kept.append(command)
            kept_replies.append(reply)
        for arm, question in list(self.one_shot.pending.items()):
            call: _Call = question.handle
            if call.future.done():
                move = self._answer(arm, call)
                if move is not None:
                    kept.append(move)
                    kept_replies.append(None)
        for question in self.one_shot.expired(now):
            self._warn(f"{question.request.arm} pose target: the planner did not answer within "
                       f"{self.config.timeout:g} s; the live IK takes it")
            kept.append(question.request)
            kept_replies.append(None)
        for call in list(self._plans):
            if call.future.done() or now - call.asked_at >= self.config.timeout:
                self._plans.remove(call)
                move = self._plan_answer(call)
                if move is not None:
                    kept.append(move)
                    kept_replies.append(call.reply)
        return kept, kept_replies

    def _plan(self, plan: HandsPlan, reply: Future | None, ready: bool, now: float,
              controller: WholeBodyController, q: np.ndarray) -> None:
        """Ask the planner about ``plan`` (its targets only: an arm it gives no target stays where it is)."""
        if not ready:
            self._refuse(reply, f"plan hands: no planner serves {SERVICE} (start r1-wbc planner); not moving")
            return
        targets = {request.arm: resolve(self.robot, q, request) for request in plan.requests}
        for arm in targets:  # a direct plan replaces a one-shot question pending for the arm
            self.one_shot.pending.pop(arm, None)
        call = self._question(targets, plan.time_budget or self.config.time_budget, controller)
        self._plans.append(_Call(call.future, call.targets, call.fixed, reply, now))

    def _plan_answer(self, call: _Call) -> PlannedMove | None:
        """A :class:`HandsPlan`'s answer as a move (its reply then gets the move's outcome), or None (refused: the
        reply says why)."""
        if not call.future.done():
            self._refuse(call.reply, f"plan hands: the planner did not answer within {self.config.timeout:g} s; "
                                     "not moving")
            return None
        response = call.future.result()
        if response is None or not response.reachable:
            message = "no answer" if response is None else response.message
            self._refuse(call.reply, f"plan hands: planner: {message}; not moving")
            return None
        return self._move(response, call)

    def _ask(self, request: PoseRequest, now: float, controller: WholeBodyController, q: np.ndarray) -> None:
        targets = {request.arm: resolve(self.robot, q, request)}
        for arm in ARMS:  # the other hand keeps its target, planned or tracked
            other = controller.planned_targets.get(arm) or controller.hand_targets.get(arm)
            if arm != request.arm and other is not None:
                targets[arm] = other
        self.one_shot.asked(request, self._question(targets, self.config.time_budget, controller), now)

    def _question(self, targets: dict[str, PoseTarget], time_budget: float,
                  controller: WholeBodyController) -> _Call:
        """Ask the planner for ``targets`` from the commanded configuration, an arm without a target and the torso
        (for a target in torso_link4, which moves with it) kept where they are."""
        fixed = [arm for arm in ARMS if arm not in targets]
        if any(target.frame == TORSO_FRAME for target in targets.values()):
            fixed.insert(0, "torso")
        question = CheckReach.Request()
        for arm, target in targets.items():
            if target.frame == ODOM_FRAME:  # the planner plans from where the base stands: the pose there now
                target = PoseTarget(arm, in_base(self.robot, controller.commanded_configuration(), target,
                                                 controller.base_pose), target.position_only, BASE_FRAME)
                targets[arm] = target
            setattr(question, SIDE_FIELDS[arm], codec.encode_pose_stamped(target.pose, target.frame,
                                                                        position_only=target.position_only))
        question.time_budget = float(time_budget)
        question.fixed_groups = fixed
        question.start_joint_names = [joint for group in MOTOR_GROUPS for joint in GROUP_JOINTS[group]]
        question.start_positions = [float(v) for group in MOTOR_GROUPS for v in controller.q_c[group]]
        return _Call(self.client.call_async(question), targets, tuple(fixed))

    def _answer(self, arm: str, call: _Call) -> PlannedMove | None:
        """The planner's answer to ``call`` (asked for ``arm``'s target) as a move, or None (refused: reported)."""
        response = call.future.result()
        reached = response is not None and response.reachable
        request = self.one_shot.answered(arm, call, reached)
        if request is None:  # a newer target of the arm took over
            return None
        if not reached:
            message = "no answer" if response is None else response.message
            self._reject(f"{arm} pose target: planner: {message}; not moving")
            return None
        return self._move(response, call)

    def _refuse(self, reply: Future | None, reason: str) -> None:
        """A :class:`HandsPlan` refused: its reply and the status say why."""
        self._reject(reason)
        if reply is not None:
            reply.set_result(Outcome(False, reason))

    @staticmethod
    def _move(response: CheckReach.Response, call: _Call) -> PlannedMove:
        """The planner's reaching ``response`` to ``call`` as a move of the groups that move."""
        def of_moving(values) -> dict[str, np.ndarray]:
            positions = dict(zip(response.joint_names, values))
            return {group: np.array([positions[joint] for joint in GROUP_JOINTS[group]])
                    for group in MOTOR_GROUPS if group not in call.fixed}

        width = len(response.joint_names)
        vias = tuple(of_moving(response.via_positions[k:k + width])
                     for k in range(0, len(response.via_positions), width)) if width else ()
        note = f"planned for {', '.join(call.targets)} in {response.solve_time * 1e3:.0f} ms"
        return PlannedMove(of_moving(response.positions), tuple(call.targets.values()), note, vias)


class PlanHandsServer:
    """``/r1_wbc/plan_hands`` (r1_wbc_msgs/PlanHands) on a node of its own, spun by an executor thread of its own:
    a request is validated (nothing is asked with a malformed pose), queued for the loop as a :class:`HandsPlan`
    with ``queue(plan, reply)``, and answered with the outcome the loop puts in ``reply`` (the planned move applied
    or refused), waiting at most ``timeout`` s. The controller node's own executor could not wait so: it delivers
    the planner's answer the loop is waiting for, and rclpy 7.1.5's EventsExecutor takes no coroutine service
    callbacks (ros2/rclpy#1473)."""

    def __init__(self, robot: RobotModel, queue: Callable[[HandsPlan, Future], None], timeout: float) -> None:
        self.robot, self._queue, self.timeout = robot, queue, timeout
        self.node = Node("r1_wbc_plan_hands")
        self.node.create_service(PlanHands, PLAN_HANDS, self._serve)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="r1_wbc_plan_hands", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._closing.is_set():
            self.executor.spin_once(timeout_sec=SPIN_TIMEOUT)

    def close(self) -> None:
        self._closing.set()
        self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()

    def _serve(self, request: PlanHands.Request, response: PlanHands.Response) -> PlanHands.Response:
        try:
            plan = self.plan(request)
        except CommandError as exc:
            response.success, response.message = False, f"plan hands: {exc}; not moving"
            return response
        reply: Future = Future()
        self._queue(plan, reply)
        try:
            outcome = reply.result(timeout=self.timeout)
        except FutureTimeout:
            outcome = Outcome(False, f"plan hands: no answer from the control loop within {self.timeout:g} s")
        response.success, response.message = outcome.accepted, outcome.message
        return response

    def plan(self, request: PlanHands.Request) -> HandsPlan:
        """The :class:`HandsPlan` of ``request``; raises :class:`CommandError` naming what is wrong with it."""
        requests = []
        for arm, side in SIDE_FIELDS.items():
            target = getattr(request, side)
            if not target.header.frame_id:
                continue
            p, o = target.pose.position, target.pose.orientation
            requests.append(pose_request(self.robot, arm, target.header.frame_id, np.array([p.x, p.y, p.z]),
                                         np.array([o.x, o.y, o.z, o.w])))
        if not requests:
            raise CommandError("no pose given (an empty frame_id is no target, for both hands)")
        if not math.isfinite(request.time_budget) or request.time_budget < 0.0:
            raise CommandError(f"time_budget {request.time_budget} s must be a finite number >= 0 (0: the default)")
        return HandsPlan(tuple(requests), float(request.time_budget))
