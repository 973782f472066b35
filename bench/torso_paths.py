"""Is there a path within the torque limits to the configurations that bench/plan.py's hard targets come from?

Run: ``.venv/bin/python bench/torso_paths.py [--kind low] [--targets 40] [--seed 0] [--step 0.1]``.

For each case of ``bench/plan.py``'s target set of one kind (default: the low targets, which no planned move reaches
today), it takes the holdable configuration the case's hand targets were drawn from (a goal that exists) and prints:

- the largest static load on the straight joint path from the ready pose to it (share of a joint's torque limit,
  every torso and arm joint, payloads included) and the router's verdict on that path
  (:meth:`r1_wbc.planning.route.Router.route`, what planned moves use: static loads within
  ``route.PATH_TORQUE_SHARE`` of a limit, self-contact avoided);
- the bottleneck of the lightest torso path on a lattice of the torso's three pitch joints (``--step`` rad apart):
  the smallest share ``L`` such that a path of lattice neighbours joins the ready pose's node to the goal's with
  every node's largest static load within ``L`` of its limit, while the torso's yaw and both arms take any of a
  set of postures (the ready pose's, the goal's, all zero and a few of the goal solver's seed bank; the yaw at 0,
  the goal's and ±90°), changed at any node for free.

The lattice checks no self-contact and charges nothing for a change of posture, so a real path needs at least that
share, to the lattice's resolution.
"""

from __future__ import annotations

import argparse
import heapq
import itertools

import numpy as np
from plan import KINDS, drawn_targets

from r1_wbc.planning.goal import GoalSolver
from r1_wbc.planning.route import PATH_TORQUE_SHARE
from r1_wbc.planning.sampling import HoldableSampler
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import RobotModel

PITCH = 3                # the torso's pitch joints lead the goal solver's x (torso J1..J3, then the yaw J4, the arms)
BANK_POSTURES = 5        # seed-bank arm postures added to the ready pose's, the goal's and all zero
NEIGHBOURS = [step for step in itertools.product((-1, 0, 1), repeat=PITCH) if any(step)]


class Lattice:
    """The largest static load share (of a torque limit) at each node of the torso-pitch lattice, per posture."""

    def __init__(self, solver: GoalSolver, start: np.ndarray, step: float) -> None:
        self.solver, self.start = solver, start
        self.router = solver.router
        self.axes = [np.arange(solver.lower[i], solver.upper[i] + 1e-9, step) for i in range(PITCH)]
        self.shape = tuple(len(axis) for axis in self.axes)
        self.grid = np.stack(np.meshgrid(*self.axes, indexing="ij"), axis=-1).reshape(-1, PITCH)

    def node(self, x: np.ndarray) -> tuple[int, ...]:
        return tuple(int(np.argmin(np.abs(axis - value))) for axis, value in zip(self.axes, x[:PITCH]))

    def load(self, x: np.ndarray) -> float:
        """The largest static load of the goal solver's joints ``x`` as a share of its joint's torque limit."""
        q = self.start.copy()
        q[self.solver.index] = x
        return float(np.max(np.abs(self.router.static_torques(q)) / self.router.torque_limits))

    def shares(self, posture: np.ndarray) -> np.ndarray:
        """The largest load share at every node with the torso's yaw and the arms of ``posture`` (x row)."""
        x = posture.copy()
        out = np.empty(len(self.grid))
        for i, pitch in enumerate(self.grid):
            x[:PITCH] = pitch
            out[i] = self.load(x)
        return out.reshape(self.shape)

    def bottleneck(self, loads: np.ndarray, start: tuple[int, ...], goal: tuple[int, ...]) -> float:
        """The least largest share over paths from ``start`` (posture 0, node) to ``goal`` (posture, node), moving to a
        lattice neighbour in one posture or changing posture at a node: a Dijkstra search on the running maximum."""
        best = {start: loads[start]}
        queue = [(loads[start], start)]
        postures = len(loads)
        while queue:
            worst, state = heapq.heappop(queue)
            if state == goal:
                return float(worst)
            if worst > best[state]:
                continue
            posture, cell = state[0], state[1:]
            moves = [(posture, *(c + d for c, d in zip(cell, step))) for step in NEIGHBOURS]
            moves += [(other, *cell) for other in range(postures) if other != posture]
            for move in moves:
                if any(not 0 <= c < n for c, n in zip(move[1:], self.shape)):
                    continue
                value = max(worst, loads[move])
                if value < best.get(move, np.inf):
                    best[move] = value
                    heapq.heappush(queue, (value, move))
        return float("inf")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kind", choices=KINDS, default="low", help="which cases of the target set (default low)")
    parser.add_argument("--targets", type=int, default=40, help="targets in the set (default 40, as bench/plan.py)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the target set (default 0)")
    parser.add_argument("--step", type=float, default=0.1, help="lattice spacing, rad (default 0.1)")
    args = parser.parse_args()
    robot, config = RobotModel(), load_config()
    solver = GoalSolver(robot, config)
    start, cases = drawn_targets(robot, config, HoldableSampler(robot, config, solver.exact), args.targets, args.seed)
    lattice = Lattice(solver, start, args.step)
    x_ready = start[solver.index]
    bank = lattice.router.bank  # the goal solver's seed bank: clear, holdable configurations
    print(f"torso paths to the configurations of bench/plan.py's {args.kind!r} targets (seed {args.seed}): largest "
          f"static load as a share of a torque limit; router's path bound {PATH_TORQUE_SHARE:.0%}; lattice "
          f"{'x'.join(map(str, lattice.shape))} nodes over torso J1..J3, {args.step:g} rad apart")
    print(f"{'case':>4}  {'straight':>8}  {'router':>8}  {'lattice, 2 postures':>20}  {'lattice, all postures':>22}")
    for number, (kind, q, _targets) in enumerate(cases):
        if kind != args.kind:
            continue
        x_goal = q[solver.index]
        straight = max(lattice.load(x_ready + s * (x_goal - x_ready)) for s in np.linspace(0.0, 1.0, 60))
        routed = lattice.router.route(start, x_ready, x_goal, solver.lower, solver.upper, 5.0)
        arms = [x_ready[4:], x_goal[4:], np.zeros(len(x_ready) - 4)]
        arms += [bank[i, 4:] for i in np.linspace(0, len(bank) - 1, BANK_POSTURES).astype(int)]
        postures = []
        for arm_joints, yaw in itertools.product(arms, (0.0, x_goal[3], np.pi / 2, -np.pi / 2)):
            posture = x_ready.copy()
            posture[3], posture[4:] = yaw, arm_joints
            postures.append(posture)
        loads = np.stack([lattice.shares(p) for p in postures])
        begin, end = (0, *lattice.node(x_ready)), (5, *lattice.node(x_goal))  # ready's arms at yaw 0; the goal's
        two = lattice.bottleneck(loads[[0, 5]], begin, (1, *end[1:]))
        every = lattice.bottleneck(loads, begin, end)
        print(f"{number:>4}  {straight:>8.0%}  {'routed' if routed.clear else 'none':>8}  {two:>20.0%}  {every:>22.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
