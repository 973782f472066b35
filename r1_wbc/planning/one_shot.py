"""Which hand targets go through the planner: one-shot targets told from streams by their timing.

The vendor's hand target topics carry both kinds: a client that sends one pose and waits, and a teleoperation or
visual-servoing client that streams poses at 10–100 Hz. A stream wants the live IK (each target a small step from
the last); a one-shot target far from the hand wants the planner, which finds goals the IK stalls before
(:mod:`r1_wbc.planning.goal`). Per arm, a pose target ``T`` arriving at ``t`` is routed:

- **drop**: ``T`` repeats the arm's last target (same frame, kind and pose) while that target is being planned or
  its planned move is under way, or after the planner found no way to it, or after its planned move arrived while
  the controller still holds a hand target for the arm (a client re-sending its one-shot target);
- **stream**: ``T`` differs from the arm's previous target, which arrived less than ``stream_window`` s before:
  the live IK takes it at once, and a plan still pending for the arm is abandoned (its answer is ignored); so does
  a stream's target repeated (a teleoperation client resting on its last pose keeps sending it);
- **plan**: otherwise (also a repeat of a target reached before, where the arm has been sent elsewhere since).
  The caller asks the planner and reports the question with :meth:`OneShotTargets.asked`; the answer is the
  caller's to turn into a move (:meth:`OneShotTargets.answered`), and a question left unanswered for ``timeout`` s
  comes back from :meth:`OneShotTargets.expired` for the live IK.

Nothing here moves anything or talks to a planner: the ROS node does both.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from r1_wbc.control.commands import PoseRequest
from r1_wbc.robot.config import PlanningConfig

SAME_POSE = 1e-9  # m (and per element of the rotation): two poses closer than this are one target


class Route(str, Enum):
    DROP = "drop"
    STREAM = "stream"
    PLAN = "plan"


@dataclass(frozen=True)
class Question:
    """A target the planner was asked about: the request, the caller's ``handle`` for the answer (a future), and
    when it was asked (s, monotonic)."""

    request: PoseRequest
    handle: Any
    asked_at: float


def same_target(a: PoseRequest, b: PoseRequest) -> bool:
    """Whether two pose requests ask for the same target (frame, kind and pose within :data:`SAME_POSE`)."""
    return (a.arm == b.arm and a.frame == b.frame and a.position_only == b.position_only
            and bool(np.all(np.abs(a.pose - b.pose) <= SAME_POSE)))


class OneShotTargets:
    """The routing of the module docstring, per arm."""

    def __init__(self, config: PlanningConfig) -> None:
        self.config = config
        self._last: dict[str, tuple[PoseRequest, float]] = {}  # arm → (latest target, its arrival)
        self._settled: dict[str, tuple[PoseRequest, bool]] = {}  # arm → (last target answered, reached)
        self._streaming: set[str] = set()  # arms whose latest targets came as a stream
        self.pending: dict[str, Question] = {}

    def route(self, request: PoseRequest, now: float, moving: bool, holding: bool) -> Route:
        """How to take ``request`` arriving at ``now`` (s, monotonic); ``moving``: the arm's planned move is under
        way; ``holding``: the controller holds (or tracks) a hand target for the arm."""
        arm = request.arm
        last = self._last.get(arm)
        self._last[arm] = (request, now)
        if last is not None and same_target(last[0], request):
            if arm in self.pending or moving:
                return Route.DROP
            if arm in self._streaming:  # a stream resting on its last pose
                return Route.STREAM
            settled = self._settled.get(arm)
            if settled is not None and same_target(settled[0], request) and (holding or not settled[1]):
                return Route.DROP
            return Route.PLAN
        self._settled.pop(arm, None)
        if last is not None and now - last[1] < self.config.stream_window:
            self.pending.pop(arm, None)
            self._streaming.add(arm)
            return Route.STREAM
        self._streaming.discard(arm)
        return Route.PLAN

    def asked(self, request: PoseRequest, handle: Any, now: float) -> None:
        """The planner was asked about ``request`` at ``now``; ``handle`` will bring its answer."""
        self.pending[request.arm] = Question(request, handle, now)

    def answered(self, arm: str, handle: Any, reached: bool) -> PoseRequest | None:
        """The answer to ``handle`` came (``reached``: the planner found a goal): the request it answers, if it is
        still the arm's pending one (else None: a newer target took over, and the answer is stale)."""
        question = self.pending.get(arm)
        if question is None or question.handle is not handle:
            return None
        del self.pending[arm]
        self._settled[arm] = (question.request, reached)
        return question.request

    def expired(self, now: float) -> list[Question]:
        """The questions unanswered for ``timeout`` s, now given up (their targets are for the live IK)."""
        late = [q for q in self.pending.values() if now - q.asked_at >= self.config.timeout]
        for question in late:
            del self.pending[question.request.arm]
        return late
