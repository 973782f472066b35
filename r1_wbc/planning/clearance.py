"""Smooth self-collision clearances for the goal solver, one per pair of links, from the URDF's collision primitives.

A gradient-based solver needs clearances that are smooth in the configuration, and few of them; coal's exact
distances (:mod:`r1_wbc.control.self_collision`) are neither. So, for a pair of links, one of them (the thinner
cylinder: its covers overhang least) is sampled and the other kept whole:

- a sampled collision cylinder (radius ``r``, half length ``h``) stands as ``n`` points on its axis, spaced at most
  ``r`` apart from ``t = min(r/2, h)`` inside one end to ``t`` inside the other, each the centre of a sphere of
  radius ``R = √(r² + t²)`` (``≤ 1.12·r``): the spheres cover the cylinder, rims included;
- the point's distance to a whole cylinder (axial offset ``a`` from its centre, radial distance ``ρ``; excess
  ``e = (ρ − r, |a| − h)``) or box (centre ``c`` in the box frame, half sides ``h``; ``e_k = |c_k| − h_k``) is
  ``√(Σ pos(e_k)² + ε²) − ε + neg(LSE_β(e))``: the exact distance outside the solid, continuously differentiable,
  and about the depth inside it (negative), with ``LSE_β(e) = log(Σ exp(β·e_k))/β`` a smooth maximum and ``pos``,
  ``neg`` and ``|·|`` smoothed over ``ε`` (:data:`EPSILON`);
- a point's clearance is that distance less ``R`` (and less ``2ε``, what the smoothing may add), and the pair's
  the soft minimum ``−LSE_β(−d_i)`` over its points, at most their true minimum.

So the clearance is at most coal's distance (the tests check it), and near contact at most about ``0.12·r`` radially
(the covers) plus ``log(n)/β`` (the soft minimum) less, or ``R − t`` (``0.62·r``) at the sampled cylinder's ends,
where its spheres overhang the flat end. ``β`` is :data:`SHARPNESS`. A pair of boxes is not supported (no
listed pair has one).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from r1_wbc.control.self_collision import cylinder_cover
from r1_wbc.robot.model import RobotModel

SHARPNESS = 500.0  # 1/m: β of the smooth maxima and minima (log(n)/β: 1.4 mm for 2, 4.2 mm for 8 terms)
EPSILON = 1e-4  # m: |x| smoothed as √(x² + ε²), max(x, 0) as (x + √(x² + ε²))/2
SMOOTHING_BIAS = 2.0 * EPSILON  # m: what the smoothed |x| and max can add to a distance, taken off every clearance


@dataclass(frozen=True)
class Cylinder:
    """A collision cylinder at ``placement`` (its axis along z) in the frame of model joint ``joint``: half length
    and radius (m), and the points that stand for it when sampled (in the joint frame; covering radius, m)."""

    joint: int
    placement: pin.SE3
    half_length: float
    radius: float
    points: tuple[np.ndarray, ...]
    point_radius: float


@dataclass(frozen=True)
class Box:
    """A box of half sides ``half`` (m) at ``placement`` in the frame of model joint ``joint``."""

    joint: int
    placement: pin.SE3
    half: np.ndarray


def cover(robot: RobotModel, link: str, geometry: pin.GeometryModel) -> Cylinder | Box:
    """``link``'s collision cylinder, or its collision box."""
    name = f"{link}_0"
    if not geometry.existGeometryName(name):
        raise ValueError(f"{link} has no collision primitive in {robot.urdf_path}")
    item = geometry.geometryObjects[geometry.getGeometryId(name)]
    shape = item.geometry
    kind = type(shape).__name__
    if kind == "Box":
        return Box(item.parentJoint, item.placement, np.asarray(shape.halfSide, float))
    if kind != "Cylinder":
        raise ValueError(f"{link}: a {kind} collision primitive is not supported (cylinders and boxes are)")
    radius, half_length = float(shape.radius), float(shape.halfLength)
    offsets, ball_radius = cylinder_cover(radius, half_length)
    points = tuple(item.placement.act(np.array([0.0, 0.0, z])) for z in offsets)
    return Cylinder(item.parentJoint, item.placement, half_length, radius, points, ball_radius)


def _smooth_abs(x: ca.SX) -> ca.SX:
    return ca.sqrt(x * x + EPSILON * EPSILON)


def _positive(x: ca.SX) -> ca.SX:
    """``max(x, 0)``, smoothed over ε."""
    return (x + ca.sqrt(x * x + EPSILON * EPSILON)) / 2.0


def _negative(x: ca.SX) -> ca.SX:
    """``min(x, 0)``, smoothed over ε."""
    return (x - ca.sqrt(x * x + EPSILON * EPSILON)) / 2.0


def _soft_max(values: Sequence[ca.SX]) -> ca.SX:
    """``LSE_β``: at least the largest value, at most ``log(n)/β`` above it. Written about the largest value ``m``
    (``m + log(Σ exp(β·(v − m)))/β``, the same function and derivatives) so that no exponential overflows."""
    largest = ca.mmax(ca.vertcat(*values))
    return largest + ca.log(sum(ca.exp(SHARPNESS * (v - largest)) for v in values)) / SHARPNESS


def _outside_or_depth(excess: Sequence[ca.SX]) -> ca.SX:
    """From a point's excess over a convex solid's slabs (``|c_k| − h_k``; radial and axial for a cylinder): its
    distance to the solid outside it, ``√(Σ pos(e_k)² + ε²) − ε``, plus ``neg(LSE_β(e))``, the depth inside."""
    outside = ca.sqrt(sum(_positive(e) ** 2 for e in excess) + EPSILON * EPSILON) - EPSILON
    return outside + _negative(_soft_max(excess))


def _excess(local: ca.SX, solid: Cylinder | Box) -> list[ca.SX]:
    """A point's excess (m) over the slabs of ``solid``, from the point in the solid's frame: ``|c_k| − h_k`` for a
    box, ``(ρ − r, |a| − h)`` for a cylinder."""
    if isinstance(solid, Box):
        return [_smooth_abs(local[k]) - float(solid.half[k]) for k in range(3)]
    radial = ca.sqrt(local[0] * local[0] + local[1] * local[1] + EPSILON * EPSILON) - solid.radius
    return [radial, _smooth_abs(local[2]) - solid.half_length]


def _world(placements: Sequence[tuple[ca.SX, ca.SX]], joint: int, point: np.ndarray) -> ca.SX:
    rotation, position = placements[joint]
    return position + rotation @ ca.SX(point)


class Clearances:
    """Per pair of links, the smooth clearance (m; negative: overlap) as a CasADi expression of the joint placements
    of :class:`r1_wbc.planning.symbolic.SymbolicModel` (see the module docstring)."""

    def __init__(self, robot: RobotModel, pairs: Sequence[tuple[str, str]]) -> None:
        geometry = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
        self.pairs = [tuple(pair) for pair in pairs]
        self.covers = {link: cover(robot, link, geometry) for pair in self.pairs for link in pair}
        for a, b in self.pairs:
            if isinstance(self.covers[a], Box) and isinstance(self.covers[b], Box):
                raise ValueError(f"pair {a}/{b}: two boxes are not supported")

    def expressions(self, placements: Sequence[tuple[ca.SX, ca.SX]]) -> ca.SX:
        """The clearance of each pair, in :attr:`pairs` order."""
        values = []
        for a, b in self.pairs:
            first, second = self.covers[a], self.covers[b]
            if isinstance(first, Box) or (isinstance(second, Cylinder) and second.radius < first.radius):
                first, second = second, first
            rotation, position = placements[second.joint]
            solid_rotation = rotation @ ca.SX(second.placement.rotation)
            solid_centre = position + rotation @ ca.SX(second.placement.translation)
            gaps = []
            for point in (_world(placements, first.joint, p) for p in first.points):
                local = solid_rotation.T @ (point - solid_centre)
                excess = _excess(local, second)
                gaps.append(_outside_or_depth(excess) - first.point_radius - SMOOTHING_BIAS)
            values.append(-_soft_max([-g for g in gaps]))
        return ca.vertcat(*values) if values else ca.SX(0, 1)
