"""Braking a discrete joint motion within its acceleration and jerk limits.

A motion sampled every ``dt`` s moves by ``Δq_k = v_k·dt`` in step k, with ``a_k = (v_k − v_{k−1})/dt``. Its next
acceleration is bounded by the jerk limit j and the acceleration limit A,

    max(−A, a_{k−1} − j·dt) ≤ a_k ≤ min(A, a_{k−1} + j·dt),

and, so that a velocity bound ``v ≤ v_hi`` can still be kept by ramping the acceleration back to zero at the jerk
limit (the velocity then grows by ``a²/(2j)`` more), by ``v_{k−1} + a_k·dt + a_k²/(2j) ≤ v_hi``, that is
``a_k ≤ j·(−dt + √(dt² + 2·(v_hi − v_{k−1})/j))`` (:func:`rising_acceleration_limit`). With the bound at zero
velocity this is the fastest stop that the jerk limit allows and that ends at rest instead of passing through zero
(:func:`braking_acceleration`: how the IK's motion ends when its step is refused). Units: rad, rad/s, rad/s²,
rad/s³, s.
"""

from __future__ import annotations

import numpy as np


def rising_acceleration_limit(room: np.ndarray, dt: float, max_jerk: np.ndarray) -> np.ndarray:
    """The largest acceleration of the next ``dt`` step after which the velocity, with the acceleration then ramped
    to zero at ``max_jerk``, rises by no more than ``room`` (rad/s): ``a·dt + a²/(2j) ≤ room``, so
    ``a = j·(−dt + √(dt² + 2·room/j))``; for ``room < 0`` (beyond the bound already) ``room/dt``, the step back."""
    room = np.asarray(room, dtype=float)
    rising = max_jerk * (-dt + np.sqrt(dt * dt + 2.0 * np.maximum(room, 0.0) / max_jerk))
    return np.where(room >= 0.0, rising, room / dt)


def braking_acceleration(velocity: np.ndarray, acceleration: np.ndarray, dt: float, max_acceleration: np.ndarray,
                         max_jerk: np.ndarray) -> np.ndarray:
    """The next step's acceleration (rad/s²) of the fastest stop that the jerk limit allows and that ramps the
    deceleration out by zero velocity rather than passing through it: towards zero, as hard as
    ``v + a·dt − a²/(2j) ≥ 0`` (for v > 0; :func:`rising_acceleration_limit` of ``room = |v|``) and the jerk
    and acceleration box (``max(−A, a_{k−1} − j·dt) ≤ a ≤ min(A, a_{k−1} + j·dt)``) allow; where the box leaves
    no such value (decelerating too hard already), the box's end nearest to it."""
    velocity = np.asarray(velocity, dtype=float)
    jerk_step = max_jerk * dt
    lower = np.maximum(-max_acceleration, acceleration - jerk_step)
    upper = np.maximum(lower, np.minimum(max_acceleration, acceleration + jerk_step))  # beyond A: back at j
    ideal = -np.sign(velocity) * rising_acceleration_limit(np.abs(velocity), dt, max_jerk)
    return np.clip(ideal, lower, upper)
