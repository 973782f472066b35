"""Jerk-limited motion with Ruckig: joint moves, Cartesian target smoothing and velocity ramps.

Each wraps one of Ruckig's interfaces (community edition): from the current position, velocity and acceleration to a
target, time-optimal under per-DoF velocity, acceleration and jerk limits, all DoFs synchronised to finish together.
A plan is computed once (``Ruckig.calculate``) and sampled at the motion's own time (``Trajectory.at_time``):
:meth:`step` advances that time by the real elapsed ``period`` (s), so a late control tick catches up on the plan
instead of stretching it. Ruckig's community edition ignores position limits, so callers keep targets inside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Trajectory


class TrajectoryError(RuntimeError):
    """Ruckig could not plan the requested motion (its result code is in the message)."""


@dataclass
class MotionSample:
    """One control period of a planned motion: position, velocity, acceleration (per DoF) and whether it ended."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    finished: bool


SNAP = 1e-9  # m, rad (and per second, per second²): below this a DoF counts as at its target and at rest
STRAIGHT_MIN = 1e-4  # rad: a DoF moving less keeps its own limits in a straight move


def straight_limits(distances: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray,
                    max_jerk: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Limits under which a rest-to-rest move of each DoF by ``distances`` follows one profile ``s(t)`` from 0 to 1,
    scaled by its distance: the move runs on the straight line in joint space. ``s``'s own limits are the tightest
    of the DoFs', ``v_s = min_k v_k/|d_k|`` (``a_s``, ``j_s`` alike), and DoF ``k``'s become ``v_s·|d_k|`` (at most
    ``v_k``), ``a_s·|d_k|``, ``j_s·|d_k|``: its time-optimal profile is then ``d_k·s(t)``. DoFs that move less than
    :data:`STRAIGHT_MIN` keep their limits (they are there at once, and Ruckig's time synchronisation stretches
    them)."""
    distance = np.abs(np.asarray(distances, float))
    moving = distance > STRAIGHT_MIN
    limits = [np.asarray(v, float) for v in (max_velocity, max_acceleration, max_jerk)]
    if not moving.any():
        return limits[0], limits[1], limits[2]
    scaled = [np.where(moving, float(np.min(v[moving] / distance[moving])) * distance, v) for v in limits]
    return scaled[0], scaled[1], scaled[2]


def position_range(trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """The exact lowest and highest position of each DoF over ``trajectory`` (its units), from its constant-jerk
    segments (the brake before each profile and the profile's seven phases): on a segment from ``(p, v, a)`` with
    jerk j the position is a cubic, whose extremes lie at its ends or where ``v + a·t + j·t²/2 = 0``.

    Not Ruckig's ``position_extrema``: in the community edition (0.19) they are wrong for synchronised profiles, by
    up to 0.9 rad in 200 random 6-DoF moves of ours (pantor/ruckig#215), and stale for the velocity interface on a
    reused :class:`Trajectory`."""
    dofs = trajectory.degrees_of_freedom
    low, high = np.full(dofs, np.inf), np.full(dofs, -np.inf)
    for section in trajectory.profiles:
        for dof, profile in enumerate(section):
            brake = profile.brake
            segments = [(brake.p[k], brake.v[k], brake.a[k], brake.j[k], brake.t[k]) for k in range(2)
                        if brake.duration > 0.0 and brake.t[k] > 0.0]
            segments += [(profile.p[k], profile.v[k], profile.a[k], profile.j[k], profile.t[k]) for k in range(7)]
            values = [profile.p[7]]
            for p, v, a, j, duration in segments:
                values.append(p)
                times = [duration]
                if j != 0.0:
                    disc = a * a - 2.0 * j * v
                    if disc >= 0.0:
                        root = math.sqrt(disc)
                        times += [(-a - root) / j, (-a + root) / j]
                elif a != 0.0:
                    times.append(-v / a)
                for t in times:
                    if 0.0 < t <= duration:
                        values.append(p + v * t + a * t * t / 2.0 + j * t ** 3 / 6.0)
            low[dof], high[dof] = min(low[dof], *values), max(high[dof], *values)
    return low, high


class _RuckigPositionMotion:
    """A Ruckig position-interface plan, sampled at its own time.

    :attr:`inp` holds the last plan's input (its target and limits); :attr:`position`, :attr:`velocity` and
    :attr:`acceleration` the latest sample."""

    def __init__(self, dofs: int, max_velocity: np.ndarray, max_acceleration: np.ndarray,
                 max_jerk: np.ndarray) -> None:
        self.dofs = dofs
        self.otg = Ruckig(dofs)
        self.inp = InputParameter(dofs)
        self.trajectory = Trajectory(dofs)
        self.max_velocity = np.asarray(max_velocity, dtype=float)
        self.max_acceleration = np.asarray(max_acceleration, dtype=float)
        self.max_jerk = np.asarray(max_jerk, dtype=float)
        self.inp.max_velocity = self.max_velocity.tolist()
        self.inp.max_acceleration = self.max_acceleration.tolist()
        self.inp.max_jerk = self.max_jerk.tolist()
        self.position = np.zeros(dofs)
        self.velocity = np.zeros(dofs)
        self.acceleration = np.zeros(dofs)
        self.time = 0.0
        self.duration = 0.0
        self.finished = True

    def plan(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, target: np.ndarray,
             max_velocity: np.ndarray | None = None, minimum_duration: float | None = None,
             slowdown: float = 1.0, limits: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> float:
        """Plan from the given state to ``target`` at rest; returns the motion's duration (s), at least
        ``minimum_duration`` (s) where given (to finish together with another group's move). ``limits``: velocity,
        acceleration and jerk limits for this move in place of the configured ones (e.g. :func:`straight_limits`).
        ``slowdown`` ``k ≥ 1`` divides the velocity, acceleration and jerk limits by ``k``, ``k²`` and ``k³``: from
        rest, the same move ``k`` times slower (its torques beyond gravity ``k²`` times smaller).

        A DoF at rest within ``SNAP`` of its target is planned as already there: Ruckig's step 2 can fail on
        differences of 1e-13 (a client re-sending the pose it is resting at)."""
        position = np.asarray(position, dtype=float)
        target = np.asarray(target, dtype=float).copy()
        at_rest = (np.abs(velocity) < SNAP) & (np.abs(acceleration) < SNAP) & (np.abs(target - position) < SNAP)
        target[at_rest] = position[at_rest]
        self.inp.current_position = position.tolist()
        self.inp.current_velocity = np.asarray(velocity, dtype=float).tolist()
        self.inp.current_acceleration = np.asarray(acceleration, dtype=float).tolist()
        self.inp.target_position = target.tolist()
        self.inp.target_velocity = [0.0] * self.dofs
        self.inp.target_acceleration = [0.0] * self.dofs
        velocity_limit, acceleration_limit, jerk_limit = limits or (self.max_velocity, self.max_acceleration,
                                                                    self.max_jerk)
        limit = velocity_limit / slowdown
        limit = limit if max_velocity is None else np.minimum(limit, max_velocity)
        self.inp.max_velocity = limit.tolist()
        self.inp.max_acceleration = (acceleration_limit / slowdown ** 2).tolist()
        self.inp.max_jerk = (jerk_limit / slowdown ** 3).tolist()
        self.inp.minimum_duration = minimum_duration
        try:
            result = self.otg.calculate(self.inp, self.trajectory)
        except (RuckigError, ValueError) as exc:  # ValueError: a result code the binding's enum lacks (-101)
            raise TrajectoryError(f"Ruckig failed to plan the motion: {exc}") from None
        if result not in (Result.Working, Result.Finished):
            raise TrajectoryError(f"Ruckig failed to plan the motion: {result.name}")
        self.position, self.velocity = position.copy(), np.asarray(velocity, dtype=float).copy()
        self.acceleration = np.asarray(acceleration, dtype=float).copy()
        self.time, self.duration = 0.0, float(self.trajectory.duration)
        self.finished = False
        return self.duration

    def step(self, period: float) -> MotionSample:
        """The plan ``period`` seconds later; at its end exactly the target, at rest."""
        if not self.finished:
            self.time += period
            if self.time >= self.duration:
                self.position = np.array(self.inp.target_position)
                self.velocity, self.acceleration = np.zeros(self.dofs), np.zeros(self.dofs)
                self.finished = True
            else:
                position, velocity, acceleration = self.trajectory.at_time(self.time)
                self.position, self.velocity = np.array(position), np.array(velocity)
                self.acceleration = np.array(acceleration)
        return MotionSample(self.position.copy(), self.velocity.copy(), self.acceleration.copy(), self.finished)


class JointMotion(_RuckigPositionMotion):
    """Synchronised, time-optimal, jerk-limited move of a joint group to a target (rad, rad/s, rad/s², rad/s³).

    :meth:`start` plans from the current state; ``velocity_cap`` (per joint, rad/s) lowers the velocity limits
    for this move only (the vendor's per-joint speed field). Ruckig's community edition ignores position limits,
    and a move that starts with velocity can overshoot: when the planned path leaves ``[lower, upper]`` the move
    is planned from rest at the current position instead (p_des stays continuous; v_des restarts from 0).
    """

    def __init__(self, dofs: int, max_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray,
                 lower: np.ndarray, upper: np.ndarray) -> None:
        super().__init__(dofs, max_velocity, max_acceleration, max_jerk)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)

    def start(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, target: np.ndarray,
              velocity_cap: np.ndarray | None = None, minimum_duration: float | None = None,
              slowdown: float = 1.0, limits: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> float:
        """Plan the move (lasting at least ``minimum_duration`` s where given, under ``limits`` where given, slowed
        down by ``slowdown``: see :meth:`plan`); returns its duration (s)."""
        duration = self.plan(position, velocity, acceleration, target, velocity_cap, minimum_duration, slowdown,
                             limits)
        low, high = position_range(self.trajectory)
        if np.any(low < self.lower - 1e-9) or np.any(high > self.upper + 1e-9):
            zeros = np.zeros(self.dofs)
            duration = self.plan(position, zeros, zeros, target, velocity_cap, minimum_duration, slowdown, limits)
        return duration


class PoseSmoother:
    """Jerk-limited approach of a pose target (positions in m, angles in rad, limits per Cartesian axis).

    The smoothed pose is ``(p, R_ref · exp(r))``: position ``p`` and a rotation vector ``r`` relative to a
    reference orientation ``R_ref``, six DoFs planned together by Ruckig so that translation and rotation finish
    together. Each new target re-bases ``R_ref`` on the current smoothed orientation (``r`` = 0, with its rate
    carried over through the right Jacobian of exp), so one-shot targets and targets streamed at 10–100 Hz are
    handled alike: the motion always continues from where it is, with continuous velocity and acceleration.
    """

    def __init__(self, linear: tuple[float, float, float], angular: tuple[float, float, float]) -> None:
        """``linear`` = (m/s, m/s², m/s³) and ``angular`` = (rad/s, rad/s², rad/s³) limits."""
        limits = np.array([linear] * 3 + [angular] * 3).T
        self.motion = _RuckigPositionMotion(6, limits[0], limits[1], limits[2])
        self.reference = np.eye(3)
        self.state = np.zeros(6)
        self.velocity = np.zeros(6)
        self.acceleration = np.zeros(6)
        self.target: np.ndarray | None = None

    def reset(self, pose: np.ndarray) -> None:
        """Rest at ``pose`` (4×4 homogeneous transform) with no target."""
        self.reference = pose[:3, :3].copy()
        self.state = np.concatenate([pose[:3, 3], np.zeros(3)])
        self.velocity = np.zeros(6)
        self.acceleration = np.zeros(6)
        self.target = None
        self.motion.finished = True

    def pose(self) -> np.ndarray:
        """The current smoothed pose (4×4)."""
        pose = np.eye(4)
        pose[:3, :3] = self.reference @ pin.exp3(self.state[3:])
        pose[:3, 3] = self.state[:3]
        return pose

    def set_target(self, target: np.ndarray) -> None:
        """Approach ``target`` (4×4) from the current smoothed state."""
        jacobian = pin.Jexp3(self.state[3:])
        rotation = self.reference @ pin.exp3(self.state[3:])
        self.velocity[3:] = jacobian @ self.velocity[3:]
        self.acceleration[3:] = jacobian @ self.acceleration[3:]
        self.reference = rotation
        self.state[3:] = 0.0
        goal = np.concatenate([target[:3, 3], pin.log3(self.reference.T @ target[:3, :3])])
        self.motion.plan(self.state, self.velocity, self.acceleration, goal)
        self.target = target.copy()

    def step(self, period: float) -> bool:
        """Advance ``period`` seconds; returns True once the target is reached (or when there is none)."""
        if self.motion.finished:
            return True
        sample = self.motion.step(period)
        self.state, self.velocity, self.acceleration = sample.position, sample.velocity, sample.acceleration
        return sample.finished

    def twist(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear velocity (m/s) and angular velocity (rad/s, in the reference frame's axes) of the smoothed pose."""
        return self.velocity[:3].copy(), self.reference @ (pin.Jexp3(self.state[3:]) @ self.velocity[3:])


ON_LINE = 1e-6  # |a × Δ| ≤ this·|a|·|Δ|: the acceleration lies along the change (a ramp can stay on its line)


class VelocityRamp:
    """Jerk-limited velocity changes (Ruckig's velocity interface): base twists, per DoF (m/s or rad/s).

    :meth:`set_target` sets the velocity to reach (re-planning from the current velocity and acceleration when it
    changes); each :meth:`step` advances the plan by the real elapsed ``period`` along a time-optimal profile under
    the acceleration and jerk limits. All DoFs are synchronised in phase: from a state whose acceleration lies
    along the change ``Δ = v₁ − v₀`` (at rest, cruising, or on such a ramp: :meth:`on_line`), the velocity moves on
    the straight line to the target, ``v(t) = v₀ + w(t)·Δ/|Δ|``, with ``w`` one jerk-limited profile under the
    tightest of the per-DoF limits along that line (``min_i a_i/|u_i|`` for ``u = Δ/|Δ|``), so a base twist keeps
    its direction. (Ruckig's own ``Synchronization.Phase`` asks for collinearity to the last bit, which a sampled
    state rarely has.) From any other state, each DoF follows Ruckig's time-synchronised profile.
    """

    def __init__(self, dofs: int, max_acceleration: np.ndarray, max_jerk: np.ndarray) -> None:
        self.dofs = dofs
        self.max_acceleration = np.asarray(max_acceleration, dtype=float).copy()
        self.max_jerk = np.asarray(max_jerk, dtype=float).copy()
        self.otg, self.inp, self.trajectory = Ruckig(dofs), InputParameter(dofs), Trajectory(dofs)
        self.line_otg, self.line_inp, self.line_trajectory = Ruckig(1), InputParameter(1), Trajectory(1)
        for inp, size in ((self.inp, dofs), (self.line_inp, 1)):
            inp.control_interface = ControlInterface.Velocity
            inp.max_velocity = [1e3] * size  # unused by the velocity interface, but must be valid
            inp.current_position = [0.0] * size
            inp.target_acceleration = [0.0] * size
        self.origin = np.zeros(dofs)     # where the line starts (the velocity when it was planned)
        self.direction: np.ndarray | None = None  # unit vector of the line; None: per-DoF profiles
        self.reset()

    def reset(self) -> None:
        """At rest, with zero target."""
        self.velocity = np.zeros(self.dofs)
        self.acceleration = np.zeros(self.dofs)
        self.target = np.zeros(self.dofs)
        self._planned = True  # at rest at the target: nothing to plan
        self.time = self.duration = 0.0

    def start(self, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        """Continue from ``velocity`` and ``acceleration`` (per DoF), with that velocity as the target."""
        self.velocity = np.asarray(velocity, dtype=float).copy()
        self.acceleration = np.asarray(acceleration, dtype=float).copy()
        self.target = self.velocity.copy()
        self._planned = False

    def set_target(self, velocity: np.ndarray) -> None:
        velocity = np.asarray(velocity, dtype=float)
        if not np.array_equal(velocity, self.target):
            self.target = velocity.copy()
            self._planned = False

    def set_max_acceleration(self, max_acceleration: np.ndarray) -> None:
        limits = np.asarray(max_acceleration, dtype=float)
        if not np.array_equal(limits, self.max_acceleration):
            self.max_acceleration = limits.copy()
            self._planned = False

    def on_line(self, target: np.ndarray) -> bool:
        """Whether a plan from the current state to ``target`` runs on the straight line between them: the current
        acceleration is zero, or lies along a change that is not zero (its part across it at most ``ON_LINE``)."""
        push = float(np.linalg.norm(self.acceleration))
        if push == 0.0:
            return True
        change = np.asarray(target, dtype=float) - self.velocity
        distance = float(np.linalg.norm(change))
        if distance == 0.0:
            return False
        across = self.acceleration - (self.acceleration @ change) / distance**2 * change
        return float(np.linalg.norm(across)) <= ON_LINE * push

    def _plan(self) -> None:
        change = self.target - self.velocity
        distance = float(np.linalg.norm(change))
        self.origin = self.velocity.copy()
        if self.on_line(self.target) and distance > 0.0:
            self.direction = change / distance
            along = np.abs(self.direction) > 0.0
            inp, otg, trajectory = self.line_inp, self.line_otg, self.line_trajectory
            inp.max_acceleration = [float((self.max_acceleration[along] / np.abs(self.direction[along])).min())]
            inp.max_jerk = [float((self.max_jerk[along] / np.abs(self.direction[along])).min())]
            inp.current_velocity = [0.0]
            inp.current_acceleration = [float(self.acceleration @ self.direction)]
            inp.target_velocity = [distance]
        else:
            self.direction = None
            inp, otg, trajectory = self.inp, self.otg, self.trajectory
            inp.max_acceleration, inp.max_jerk = self.max_acceleration.tolist(), self.max_jerk.tolist()
            inp.current_velocity = self.velocity.tolist()
            inp.current_acceleration = self.acceleration.tolist()
            inp.target_velocity = self.target.tolist()
        result = otg.calculate(inp, trajectory)
        if result not in (Result.Working, Result.Finished):
            raise TrajectoryError(f"Ruckig failed to plan the velocity ramp: {result.name}")
        self.time, self.duration = 0.0, float(trajectory.duration)
        self._planned = True

    def step(self, period: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``period`` seconds; returns the new velocity and acceleration."""
        if not self._planned:
            self._plan()
        self.time += period
        if self.time >= self.duration:
            self.velocity, self.acceleration = self.target.copy(), np.zeros(self.dofs)
        elif self.direction is not None:
            _position, (speed,), (rate,) = self.line_trajectory.at_time(self.time)
            self.velocity, self.acceleration = self.origin + speed * self.direction, rate * self.direction
        else:
            _position, velocity, acceleration = self.trajectory.at_time(self.time)
            self.velocity, self.acceleration = np.array(velocity), np.array(acceleration)
        return self.velocity.copy(), self.acceleration.copy()
