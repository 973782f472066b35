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
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np
from r1_wbc_msgs.srv import CheckReach
from rclpy.node import Node

from r1_wbc.control.commands import Command, PlannedMove, PoseRequest, PoseTarget, resolve
from r1_wbc.control.controller import WholeBodyController
from r1_wbc.planning.one_shot import OneShotTargets, Route
from r1_wbc.robot.config import PlanningConfig
from r1_wbc.robot.model import ARMS, GROUP_JOINTS, MOTOR_GROUPS, TORSO_FRAME, RobotModel
from r1_wbc.ros import codec

SERVICE = "/r1_wbc/check_reach"
SIDE_FIELDS = {"left_arm": "left", "right_arm": "right"}


@dataclass(frozen=True)
class _Call:
    """One question in flight: the planner's future and the hand targets it was asked for, by arm."""

    future: object
    targets: dict[str, PoseTarget]
    fixed: tuple[str, ...]


class PlannerLink:
    """See the module docstring. ``reject(reason)`` and ``warn(text)`` report to the node's status and log."""

    def __init__(self, node: Node, robot: RobotModel, config: PlanningConfig, reject: Callable[[str], None],
                 warn: Callable[[str], None]) -> None:
        self.robot, self.config = robot, config
        self.client = node.create_client(CheckReach, SERVICE)
        self.one_shot = OneShotTargets(config)
        self._reject, self._warn = reject, warn

    def state(self) -> str:
        """For the status: "no planner", "ready", or "planning <arms>" while questions are out."""
        if self.one_shot.pending:
            return "planning " + ", ".join(sorted(self.one_shot.pending))
        return "ready" if self.client.service_is_ready() else "no planner"

    def route(self, commands: Sequence[Command], replies: Sequence[Future | None], now: float,
              controller: WholeBodyController, q: np.ndarray) -> tuple[list[Command], list[Future | None]]:
        """This tick's commands with the one-shot pose targets taken out (asked of the planner), and the planner's
        answers that arrived (as planned moves) and the questions given up (their targets) put in; ``q``: the
        measured configuration (frames other than base_link and torso_link4 are fixed at it)."""
        # (asked of the graph only in a tick that has a pose target: not at every tick of the loop)
        ready = any(isinstance(c, PoseRequest) for c in commands) and self.client.service_is_ready()
        kept: list[Command] = []
        kept_replies: list[Future | None] = []
        for command, reply in zip(commands, replies):
            if isinstance(command, PoseRequest) and ready:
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
        return kept, kept_replies

    def _ask(self, request: PoseRequest, now: float, controller: WholeBodyController, q: np.ndarray) -> None:
        targets = {request.arm: resolve(self.robot, q, request)}
        for arm in ARMS:  # the other hand keeps its target, planned or tracked
            other = controller.planned_targets.get(arm) or controller.hand_targets.get(arm)
            if arm != request.arm and other is not None:
                targets[arm] = other
        fixed = [arm for arm in ARMS if arm not in targets]
        if any(target.frame == TORSO_FRAME for target in targets.values()):
            fixed.insert(0, "torso")
        question = CheckReach.Request()
        for arm, target in targets.items():
            setattr(question, SIDE_FIELDS[arm], codec.encode_pose_stamped(target.pose, target.frame,
                                                                        position_only=target.position_only))
        question.time_budget = float(self.config.time_budget)
        question.fixed_groups = fixed
        question.start_joint_names = [joint for group in MOTOR_GROUPS for joint in GROUP_JOINTS[group]]
        question.start_positions = [float(v) for group in MOTOR_GROUPS for v in controller.q_c[group]]
        call = _Call(self.client.call_async(question), targets, tuple(fixed))
        self.one_shot.asked(request, call, now)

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
        positions = dict(zip(response.joint_names, response.positions))
        moving = {group: np.array([positions[joint] for joint in GROUP_JOINTS[group]])
                  for group in MOTOR_GROUPS if group not in call.fixed}
        note = f"planned for {', '.join(call.targets)} in {response.solve_time * 1e3:.0f} ms"
        return PlannedMove(moving, tuple(call.targets.values()), note)
