"""Self-collision distances at any configuration, and where a planned joint move comes too near.

The primitives are the URDF's collision geometry and the pairs are the ones the IK keeps apart (``ik.collision_pairs``,
``urdf/collisions.json``); distances by Pinocchio and coal, independent of the IK's placo.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from r1_wbc.robot.model import RobotModel

MAX_JOINT_STEP = 0.02  # rad: a move is checked at samples no joint moves more than this between (≈ 10 mm at a hand)


def cylinder_cover(radius: float, half_length: float) -> tuple[np.ndarray, float]:
    """Balls that cover a cylinder of ``radius`` and ``half_length`` (m), rims included: their centres on its axis
    (offsets from its centre along it, m), from ``t = min(r/2, h)`` inside one end to ``t`` inside the other and at
    most ``r`` apart, and their radius ``R = √(r² + t²)`` (``≤ 1.12·r``; ``R − t``, 0.62·r, beyond each flat end)."""
    inset = min(radius / 2.0, half_length)
    span = half_length - inset
    return np.linspace(-span, span, math.ceil(2.0 * span / radius) + 1), math.hypot(radius, inset)


class SelfCollisions:
    """The smallest distance (m) between the listed pairs of collision primitives at a configuration."""

    def __init__(self, robot: RobotModel, pairs: Path | Sequence[tuple[str, str]]) -> None:
        """``pairs``: link names, or a JSON file of them (``[[link_a, link_b], ...]``)."""
        self.robot = robot
        self.geometry = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
        for a, b in (json.loads(pairs.read_text()) if isinstance(pairs, Path) else pairs):
            self.geometry.addCollisionPair(pin.CollisionPair(self.geometry.getGeometryId(f"{a}_0"),
                                                             self.geometry.getGeometryId(f"{b}_0")))
        self.data = pin.GeometryData(self.geometry)
        self.model_data = robot.model.createData()
        names = [self.geometry.geometryObjects[i].name.removesuffix("_0") for i in range(self.geometry.ngeoms)]
        self.pairs: list[tuple[str, str]] = [(names[pair.first], names[pair.second])
                                             for pair in self.geometry.collisionPairs]  # in distances() order

    def distances(self, q: np.ndarray) -> np.ndarray:
        """The distance (m; negative: penetration) of each of :attr:`pairs` at ``q``."""
        pin.computeDistances(self.robot.model, self.model_data, self.geometry, self.data, q)
        return np.array([result.min_distance for result in self.data.distanceResults])

    def closest(self, q: np.ndarray) -> tuple[float, str]:
        """The smallest distance (m) between listed primitives at ``q`` (negative: penetration), and the pair.
        Pinocchio's ``computeDistances`` returns the index of the nearest pair: reading all the results back one
        by one through the binding took 5 times as long as computing them (0.4 against 0.07 ms for 83 pairs)."""
        nearest = pin.computeDistances(self.robot.model, self.model_data, self.geometry, self.data, q)
        first, second = self.pairs[nearest]
        return float(self.data.distanceResults[nearest].min_distance), f"{first}/{second}"

    def path_start(self, q: np.ndarray, margin: float) -> float | np.ndarray:
        """What :meth:`nearer` compares a path's later samples with, at its start ``q``: the smallest distance (m)
        where it is at least ``margin``, else every pair's distance (a path that starts near one pair must not
        hide another pair's approach behind it)."""
        distance, _pair = self.closest(q)
        return self.distances(q) if distance < margin else distance

    def nearer(self, q: np.ndarray, margin: float, start: float | np.ndarray) -> tuple[float, str] | None:
        """The nearest of the pairs that are nearer than ``margin`` (m) at ``q`` and nearer than at the path's
        start (``start``: :meth:`path_start`, per pair where it is an array), and its name; None if none is."""
        if np.ndim(start) == 0:
            distance, pair = self.closest(q)
            return (distance, pair) if distance < margin and distance < start - 1e-4 else None
        distances = self.distances(q)
        nearer = (distances < margin) & (distances < start - 1e-4)
        if not nearer.any():
            return None
        i = int(np.argmin(np.where(nearer, distances, np.inf)))
        return float(distances[i]), "/".join(self.pairs[i])

    def check_move(self, q: np.ndarray, set_positions: Callable[[np.ndarray, float], None], duration: float,
                   span: float, margin: float) -> str:
        """Where a move comes too near, or "": ``set_positions(q, t)`` writes the move's positions ``t`` s in into the
        configuration ``q``; the move (``duration`` s, its joints moving at most ``span`` rad) is sampled so that no
        joint moves more than :data:`MAX_JOINT_STEP` between samples. A move that brings a pair nearer than
        ``margin`` (m; negative: that far into each other), and nearer than it was at the start, is reported (one that
        starts nearer may move apart; each pair against its own start: :meth:`nearer`)."""
        set_positions(q, 0.0)
        start = self.path_start(q, margin)
        samples = max(int(np.ceil(span / MAX_JOINT_STEP)), 1)
        for t in np.linspace(0.0, duration, samples + 1)[1:]:
            set_positions(q, float(t))
            found = self.nearer(q, margin, start)
            if found is not None:
                distance, pair = found
                return (f"{pair} would come {distance * 1e3:.0f} mm apart {t:.2f} s into the move (allowed: "
                        f"{margin * 1e3:.0f} mm; negative is into each other)")
        return ""
