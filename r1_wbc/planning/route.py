"""Joint paths around self-contact and overload: via configurations for a planned move whose straight path runs into
the robot or through poses it cannot hold.

A planned move goes from the configuration ``a`` to the goal ``b`` along the straight joint path
``x(s) = a + s·(b − a)``, ``s ∈ [0, 1]`` (the controller's synchronised jerk-limited move from rest keeps to that
line: :func:`r1_wbc.control.trajectory.straight_limits`). The path is sampled so that no joint moves more than
``MAX_JOINT_STEP`` between samples, and a sample is *obstructed* where

- coal's exact distance between a listed pair of collision primitives is below :data:`PATH_CLEARANCE`, or
- a static torque ``|g_j(x)|`` (hand payloads included) is beyond ``max(s_j, σ)·τ_max,j``: the goal solver's
  share ``s_j`` of its joint's limit, or :data:`PATH_TORQUE_SHARE` ``σ`` of it if more (a low goal reached along a
  straight path leaned the torso through poses that needed twice its torque limit to hold; the torso's plant fell
  1.4 rad behind its commands on the way; the controller refuses a planned move beyond 92 %),

and more so than at the path's start (each joint's load against its own there, and where the start is nearer than
the clearance, each pair's distance against its own: a path that starts near contact, or loaded, may move away).
Where it is, the path is split at a *via*: the configuration nearest (in joint space) to the path's worst sample
``x(s*)`` (the deepest contact, else the largest overload) that is clear by ``ik.collision_margin +
VIA_CLEARANCE`` and holds its static torques within the shares (:data:`VIA_TORQUE_INSET` of them),

    min ‖v − x(s*)‖²   s.t.   clearances(v) ≥ margin + VIA_CLEARANCE,  |g(v)| ≤ ι·s·τ_max,  lower ≤ v ≤ upper

(the goal solver's smooth clearances and gravity, its Gauss–Newton SQP); failing that, the midpoint's projection, or
one of the :data:`BANK_CANDIDATES` clear holdable configurations of the solver's seed bank nearest the midpoint. Each
half is routed the same way, to a depth of :data:`MAX_DEPTH`. Before splitting, a *band* is tried: the straight
path's points every :data:`BAND_STEP` rad, each projected so, one after the other; a path through poses the torso
cannot hold (its loads grow with the lean all along the way) needs the whole of it bent. Of the vias found, those
the path can go straight past are dropped. The move then stops at each via in turn (rest to rest), which keeps every
piece a straight, checked path.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from r1_wbc.control.self_collision import MAX_JOINT_STEP, SelfCollisions
from r1_wbc.planning.sqp import GaussNewtonSQP

PATH_CLEARANCE = 0.01    # m kept along a straight piece (the controller refuses a move whose own path comes to 0)
VIA_CLEARANCE = 0.05     # m beyond ik.collision_margin asked of a via: room for the pieces on either side
MAX_DEPTH = 3            # levels of splitting: at most 7 vias
PATH_TORQUE_SHARE = 0.8  # of a torque limit a pose on the way may load statically (at least the goal solver's share)
VIA_TORQUE_INSET = 0.98  # of the goal solver's torque shares a via's static loads keep within (strictly inside)
LOAD_TOLERANCE = 0.01    # share of the path's load bound a pose may exceed it by (a goal on the bound bulges past it)
BAND_STEP = 0.3          # rad (of the joint that moves most) between the band's points
MAX_PROJECTIONS = 60     # of a route's search: the work it may do whatever the machine's speed (then: no route)
BANK_CANDIDATES = 6      # clear configurations of the bank tried as a via where the projections give no clear halves


@dataclass(frozen=True)
class Obstruction:
    """The worst sample of a straight joint path, at ``s`` (0 … 1 along it): a contact (``distance``, m, between
    ``pair``) or, with none, an overload (``share`` of ``joint``'s torque limit held statically)."""

    s: float
    distance: float | None = None
    pair: str = ""
    share: float = 0.0
    joint: str = ""

    def __str__(self) -> str:
        if self.distance is not None:
            return f"{self.pair} {self.distance * 1e3:.0f} mm apart {self.s:.0%} of the way"
        return f"{self.joint} holding {self.share:.0%} of its torque limit {self.s:.0%} of the way"


@dataclass(frozen=True)
class Route:
    """The via configurations (``x`` rows of the goal solver, in order) of a clear path, or none and ``obstruction``:
    the straight path's, which could not be routed around."""

    vias: tuple[np.ndarray, ...]
    obstruction: Obstruction | None = None

    @property
    def clear(self) -> bool:
        return self.obstruction is None


class Router:
    """Routes straight joint paths of the torso and arms around self-contact and overload (see the module docstring).

    ``exact``: coal's distances of the pairs to keep apart; ``index``: where the joints ``x`` (the goal solver's
    order) sit in a model configuration; ``static_torques(q)``: Pinocchio's gravity torques (Nm, payloads included)
    of ``torque_joints`` at the model configuration ``q``, whose limits are ``torque_limits``;
    ``constraints(x, q) → (g, ∂g/∂x)`` with bounds ``lbg``, ``ubg``: the goal solver's static torques of those joints
    (its first rows: their upper bounds are the shares) then clearances, whose lower bounds are raised by
    ``via_clearance`` for vias; ``sqp`` (:class:`r1_wbc.planning.sqp.GaussNewtonSQP`) solves the
    projections; ``bank``: clear, holdable configurations (``x`` rows), of which the :data:`BANK_CANDIDATES` nearest a
    piece's midpoint (their fixed joints set to the bounds') are tried as vias where the projections fail (a path
    that sweeps an arm through the torso has its deepest point far from any clear configuration nearby)."""

    def __init__(self, exact: SelfCollisions, index: np.ndarray, static_torques: Callable[[np.ndarray], np.ndarray],
                 torque_joints: list[str], torque_limits: np.ndarray, constraints: Callable, lbg: np.ndarray,
                 ubg: np.ndarray, sqp: GaussNewtonSQP, bank: np.ndarray, path_clearance: float = PATH_CLEARANCE,
                 via_clearance: float = VIA_CLEARANCE, max_depth: int = MAX_DEPTH) -> None:
        self.exact, self.index, self.constraints, self.sqp = exact, np.asarray(index), constraints, sqp
        self.static_torques, self.torque_joints = static_torques, torque_joints
        self.torque_limits = np.asarray(torque_limits, float)
        self.bank = np.asarray(bank, float)
        self.path_clearance, self.max_depth = path_clearance, max_depth
        rows = len(torque_joints)
        self.lbg, self.ubg = np.asarray(lbg, float).copy(), np.asarray(ubg, float).copy()
        self.path_bound = np.maximum(self.ubg[:rows], PATH_TORQUE_SHARE * self.torque_limits)
        self.lbg[rows:] += via_clearance
        self.lbg[:rows] *= VIA_TORQUE_INSET
        self.ubg[:rows] *= VIA_TORQUE_INSET
        self.torque_bound = self.ubg[:rows]  # of a via: inside the goal solver's shares
        self._deadline = 0.0  # perf_counter time: a route's search ends there
        self._projections = 0  # made in this route's search (at most MAX_PROJECTIONS)

    def obstruction(self, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> Obstruction | None:
        """The worst obstruction of the straight path from ``a`` to ``b`` (the other joints of ``q``), or None."""
        samples = max(int(np.ceil(np.abs(b - a).max() / MAX_JOINT_STEP)), 1)
        configuration = q.copy()
        start_distance = start_shares = None
        contact: Obstruction | None = None
        overload: Obstruction | None = None
        overload_share = 0.0  # of its joint's path bound
        for s in np.linspace(0.0, 1.0, samples + 1):
            x = a + s * (b - a)
            configuration[self.index] = x
            shares = np.abs(self.static_torques(configuration)) / self.path_bound
            if start_distance is None:
                start_distance, start_shares = self.exact.path_start(configuration, self.path_clearance), shares
                continue
            found = self.exact.nearer(configuration, self.path_clearance, start_distance)
            if found is not None and (contact is None or found[0] < contact.distance):
                contact = Obstruction(float(s), *found)
            over = (shares > 1.0 + LOAD_TOLERANCE) & (shares > start_shares + 1e-3)  # per joint: each its own start
            if over.any():
                worst = int(np.argmax(np.where(over, shares, -np.inf)))
                if shares[worst] > overload_share:
                    overload_share = float(shares[worst])
                    overload = Obstruction(float(s), share=float(shares[worst] * self.path_bound[worst]
                                                                 / self.torque_limits[worst]),
                                           joint=self.torque_joints[worst])
        return contact or overload

    def route(self, q: np.ndarray, a: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              time_budget: float = 1.0) -> Route:
        """A clear path from ``a`` to ``b`` through vias within ``lower`` … ``upper`` (the other joints of ``q``),
        searched for at most ``time_budget`` s (then: no route): the band first, then splitting; the vias found are
        then pruned to those the path cannot go straight past."""
        q = np.asarray(q, float)
        first = self.obstruction(q, a, b)
        if first is None:
            return Route(())
        self._deadline = time.perf_counter() + time_budget
        self._projections = 0
        vias = self._band(q, a, b, lower, upper)
        if vias is None:
            vias = self._split(q, a, b, first, lower, upper, self.max_depth)
        if vias is None:
            return Route((), first)
        return Route(tuple(self._shortcut(q, [a, *vias, b])[1:-1]))

    def _band(self, q: np.ndarray, a: np.ndarray, b: np.ndarray, lower: np.ndarray,
              upper: np.ndarray) -> list[np.ndarray] | None:
        """Vias from the straight path's points every :data:`BAND_STEP` rad (of the joint that moves most), each
        projected onto the clear, holdable configurations starting from the via before (so that the band stays on
        one branch of them; a path through poses the torso
        cannot hold needs the whole way bent, not one point of it); each piece still obstructed is split. None if a
        projection or a split fails."""
        count = int(np.ceil(np.abs(b - a).max() / BAND_STEP)) - 1
        vias, previous = [], a
        for s in np.linspace(0.0, 1.0, count + 2)[1:-1]:
            if time.perf_counter() > self._deadline:
                return None
            via = self._project(q, a + s * (b - a), (previous, a + s * (b - a), b), lower, upper)
            if via is None:
                return None
            vias.append(via)
            previous = via
        points, routed = [a, *vias, b], []
        for k, (start, end) in enumerate(zip(points[:-1], points[1:])):
            inner = self._split(q, start, end, self.obstruction(q, start, end), lower, upper, 2)
            if inner is None:
                return None
            routed += inner + ([end] if k < len(points) - 2 else [])
        return routed

    def _shortcut(self, q: np.ndarray, points: list[np.ndarray]) -> list[np.ndarray]:
        """``points`` (the path's ends and vias) less the vias the path can go straight past: from each kept point,
        on to the furthest later point with a clear straight path."""
        kept, k = [points[0]], 0
        while k < len(points) - 1:
            reach = next(j for j in range(len(points) - 1, k, -1)
                         if j == k + 1 or self.obstruction(q, points[k], points[j]) is None)
            kept.append(points[reach])
            k = reach
        return kept

    def _split(self, q: np.ndarray, a: np.ndarray, b: np.ndarray, obstruction: Obstruction | None,
               lower: np.ndarray, upper: np.ndarray, depth: int) -> list[np.ndarray] | None:
        """The vias of a clear path from ``a`` to ``b`` (whose straight path has ``obstruction``), or None."""
        if obstruction is None:
            return []
        if depth == 0 or time.perf_counter() > self._deadline:
            return None
        projections = (self._project(q, a + s * (b - a), (a + s * (b - a), a, b), lower, upper)
                       for s in dict.fromkeys((obstruction.s, 0.5)))
        nearest = np.argsort(np.linalg.norm(self.bank - (a + b) / 2.0, axis=1))[:BANK_CANDIDATES]
        banked = (self._admissible(q, np.clip(self.bank[i], lower, upper)) for i in nearest)
        for via in itertools.chain(projections, banked):
            if via is None:
                continue
            before = self._split(q, a, via, self.obstruction(q, a, via), lower, upper, depth - 1)
            if before is None:
                continue
            after = self._split(q, via, b, self.obstruction(q, via, b), lower, upper, depth - 1)
            if after is not None:
                return before + [via] + after
        return None

    def _project(self, q: np.ndarray, reference: np.ndarray, starts: tuple[np.ndarray, ...],
                 lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
        """The configuration nearest ``reference`` that is clear by the via clearance (coal's exact distance at
        least the path clearance) and within the torque shares, or None. Solved from each of ``starts`` in turn
        (the reference itself, the ends of the piece): deep in contact, or beyond a torque share, the linearised
        constraints may offer no step that lowers the merit, while from a clear end the SQP slides along them."""
        if self._projections >= MAX_PROJECTIONS:
            return None
        self._projections += 1
        identity = np.eye(len(reference))

        def linearise(x: np.ndarray) -> tuple[np.ndarray, ...]:
            g, jacobian = self.constraints(x, q)
            return x - reference, identity, np.asarray(g, float).ravel(), np.asarray(jacobian, float)

        for start in starts:
            result = self.sqp.solve(linearise, np.clip(start, lower, upper), lower, upper, self.lbg, self.ubg)
            via = self._admissible(q, np.clip(result.x, lower, upper)) if result.violation <= 1e-4 else None
            if via is not None:
                return via
        return None

    def _admissible(self, q: np.ndarray, via: np.ndarray) -> np.ndarray | None:
        """``via`` if its static torques are within the shares and coal finds it clear by the path clearance."""
        configuration = q.copy()
        configuration[self.index] = via
        if np.any(np.abs(self.static_torques(configuration)) > self.torque_bound + 1e-6):
            return None
        return via if self.exact.closest(configuration)[0] >= self.path_clearance else None
