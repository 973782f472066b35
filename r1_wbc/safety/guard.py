"""The output guard: the invariants every command sent to a motor satisfies, enforced and reported.

For every command, with ``period`` the time since the previous command of the same group (s):

- every value finite;
- ``lower ≤ p_des ≤ upper`` (operational joint limits, rad), or no further outside them than the previous ``p_des``
  (a joint held outside its range, where the measured pose started it, returns inside), wherever ``kp`` > 0 (with
  ``kp`` = 0, free-drive, ``p_des`` exerts no torque and follows the arm wherever a hand takes it), and
  ``|p_des(k) − p_des(k−1)| ≤ v_max·period``;
- ``|v_des| ≤ v_max`` (rad/s), ``0 ≤ kp ≤ kp_cfg`` (Nm/rad), ``0 ≤ kd ≤ kd_cfg`` (Nm·s/rad), ``|t_ff| ≤ τ_max`` (Nm);
- chassis: ``|steering| ≤ steering_limit`` (±90°), ``|Δsteering| ≤ steering_rate·period``,
  ``|wheel| ≤ max_wheel_speed`` (m/s); gripper strokes inside the configured range (mm) and
  ``|Δstroke| ≤ stroke_rate·period``.

A violation is corrected (a non-finite value is replaced by the last value sent, or 0 for velocities; anything
else is clamped) and reported once per episode (consecutive ticks with the same violation) with the joint, the value
and the limit. The guard counts the commands it checked and those it had to correct: with a controller that works,
the second count stays 0 outside injected faults. :func:`motor_violations` and :func:`chassis_violations` check the
same invariants without correcting anything.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from r1_wbc.control.state import ChassisCommand, MotorCommand
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS

STEERING_JOINTS: tuple[str, ...] = ("steer_fl", "steer_fr", "steer_rear")
EPSILON = 1e-9  # rounding allowance of the comparisons (rad, rad/s, Nm, mm)


@dataclass(frozen=True)
class GroupBounds:
    """The invariants of one motor group, per joint in driver order: positions (rad), velocities (rad/s), gains
    (Nm/rad, Nm·s/rad), torques (Nm)."""

    joints: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    torque: np.ndarray

    @classmethod
    def from_config(cls, config: R1Config, group: str) -> GroupBounds:
        section = config.group(group)
        return cls(GROUP_JOINTS[group], section.array("position_lower"), section.array("position_upper"),
                   section.array("velocity"), section.array("kp"), section.array("kd"), section.array("torque"))


@dataclass(frozen=True)
class ChassisBounds:
    """Chassis invariants: steering angle (rad), steering rate (rad/s), wheel speed (m/s)."""

    steering: float
    rate: float
    wheel_speed: float

    @classmethod
    def from_config(cls, config: R1Config) -> ChassisBounds:
        chassis = config.chassis
        return cls(chassis.steering_limit, chassis.steering_rate, chassis.max_wheel_speed)


def position_range(bounds: GroupBounds, previous_p_des: np.ndarray | None,
                   kp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The range a ``p_des`` may take (rad, per joint): the operational limits, widened to the previous ``p_des``
    where that was outside them (None: first command), and unbounded where ``kp`` is 0."""
    lower, upper = bounds.lower, bounds.upper
    if previous_p_des is not None:
        lower, upper = np.minimum(lower, previous_p_des), np.maximum(upper, previous_p_des)
    free = kp == 0.0
    return np.where(free, -np.inf, lower), np.where(free, np.inf, upper)


def motor_violations(bounds: GroupBounds, command: MotorCommand, previous_p_des: np.ndarray | None,
                     period: float, tolerance: float = EPSILON) -> list[str]:
    """The invariants ``command`` breaks (empty: none), given the ``p_des`` sent ``period`` s before (None: first)."""
    problems = []
    for key in ("p_des", "v_des", "kp", "kd", "t_ff"):
        values = np.asarray(getattr(command, key), dtype=float)
        if not np.all(np.isfinite(values)):
            problems.append(f"{key} not finite: {values.tolist()}")
    if problems:
        return problems
    lower, upper = position_range(bounds, previous_p_des, np.asarray(command.kp, dtype=float))
    checks = (("p_des below lower limit", lower - command.p_des),
              ("p_des above upper limit", command.p_des - upper),
              ("|v_des| above v_max", np.abs(command.v_des) - bounds.velocity),
              ("kp negative", -command.kp), ("kp above configured", command.kp - bounds.kp),
              ("kd negative", -command.kd), ("kd above configured", command.kd - bounds.kd),
              ("|t_ff| above torque limit", np.abs(command.t_ff) - bounds.torque))
    if previous_p_des is not None:
        checks += (("|Δp_des| above v_max·period", np.abs(command.p_des - previous_p_des) - bounds.velocity * period),)
    for what, excess in checks:
        for i in np.flatnonzero(excess > tolerance):
            problems.append(f"{bounds.joints[i]}: {what} by {excess[i]:.3g}")
    return problems


def chassis_violations(bounds: ChassisBounds, command: ChassisCommand, previous_steering: np.ndarray | None,
                       period: float, tolerance: float = EPSILON) -> list[str]:
    """The invariants a chassis command breaks (empty: none), given the steering angles sent ``period`` s before
    (None: first)."""
    steering, wheels = np.asarray(command.steering, float), np.asarray(command.wheel_speed, float)
    if not (np.all(np.isfinite(steering)) and np.all(np.isfinite(wheels))):
        return [f"chassis command not finite: {steering.tolist()} {wheels.tolist()}"]
    problems = [f"{STEERING_JOINTS[i]}: |angle| {steering[i]:.4f} beyond {bounds.steering}"
                for i in np.flatnonzero(np.abs(steering) - bounds.steering > tolerance)]
    problems += [f"{STEERING_JOINTS[i]}: |wheel speed| {wheels[i]:.4f} beyond {bounds.wheel_speed}"
                 for i in np.flatnonzero(np.abs(wheels) - bounds.wheel_speed > tolerance)]
    if previous_steering is not None:
        limit = bounds.rate * period
        step = np.abs(steering - previous_steering)
        problems += [f"{STEERING_JOINTS[i]}: steering step {step[i]:.4f} beyond {limit:.4f}"
                     for i in np.flatnonzero(step - limit > tolerance)]
    return problems


@dataclass(frozen=True)
class Sent:
    """The last values sent to a motor group (what a non-finite value is replaced with)."""

    p_des: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    t_ff: np.ndarray


class OutputGuard:
    """Enforces the invariants on every outgoing command: corrects violations and reports each episode once.

    :meth:`restart` gives a group the ``p_des`` its next command's step counts from (the measured pose, at start and
    after a yield). Call :meth:`end_tick` once per tick: it returns the reports of the episodes that began in the
    tick (sentences naming the joint, the value and the limit); a violation absent for a tick ends its episode.
    :attr:`checked` and :attr:`corrected` count commands (a motor group's, the chassis', a gripper's) since start.
    """

    def __init__(self, config: R1Config) -> None:
        self.bounds = {group: GroupBounds.from_config(config, group) for group in MOTOR_GROUPS}
        self.chassis_bounds = ChassisBounds.from_config(config)
        gripper = config.gripper
        self.stroke_range = (gripper.stroke_min_mm, gripper.stroke_max_mm)
        self.stroke_rate = gripper.stroke_rate_mm_s
        self.sent: dict[str, Sent] = {}
        # Bounds of [p_des, v_des, kp, kd, t_ff] per group (row 0, p_des, is rewritten each tick from the last sent).
        self._low = {g: np.array([b.lower, -b.velocity, 0.0 * b.kp, 0.0 * b.kd, -b.torque]) for g, b in
                     self.bounds.items()}
        self._high = {g: np.array([b.upper, b.velocity, b.kp, b.kd, b.torque]) for g, b in self.bounds.items()}
        self.sent_steering: np.ndarray | None = None
        self.sent_stroke: dict[str, float] = {}
        self.checked = 0
        self.corrected = 0
        self.episodes = 0
        self._reports: list[str] = []
        self._active: set[tuple[str, str]] = set()
        self._seen: set[tuple[str, str]] = set()
        self._correcting = False

    def set_gain_bounds(self, group: str, kp: np.ndarray, kd: np.ndarray) -> None:
        """New upper bounds of ``group``'s kp (Nm/rad) and kd (Nm·s/rad), per joint in driver order."""
        bounds = dataclasses.replace(self.bounds[group], kp=np.asarray(kp, dtype=float), kd=np.asarray(kd, dtype=float))
        self.bounds[group] = bounds
        self._high[group][2], self._high[group][3] = bounds.kp, bounds.kd

    def restart(self, group: str, p_des: np.ndarray) -> None:
        bounds = self.bounds[group]
        zeros = np.zeros(len(bounds.joints))
        self.sent[group] = Sent(np.asarray(p_des, dtype=float).copy(), zeros, zeros.copy(), zeros.copy())

    def end_tick(self) -> tuple[str, ...]:
        """End the tick: returns the reports of the violation episodes that began in it."""
        self._active, self._seen = self._seen, set()
        reports, self._reports = tuple(self._reports), []
        return reports

    def _flag(self, joint: str, what: str, value: float, limit: str, action: str) -> None:
        key = (joint, what)
        self._seen.add(key)
        self._correcting = True
        if key not in self._active:
            self._active.add(key)
            self.episodes += 1
            self._reports.append(f"{joint}: {what} {value:.6g} {limit}: {action}")

    def _finite(self, joints: tuple[str, ...], what: str, values: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        bad = ~np.isfinite(values)
        if not bad.any():
            return values
        for i in np.flatnonzero(bad):
            self._flag(joints[i], what, values[i], "is not finite", f"sent {fallback[i]:.6g}")
        return np.where(bad, fallback, values)

    def _clamp(self, joints: tuple[str, ...], what: str, values: np.ndarray, low: np.ndarray, high: np.ndarray,
               limit: str) -> np.ndarray:
        clamped = np.minimum(np.maximum(values, low), high)
        off = np.abs(clamped - values) > EPSILON
        if not off.any():
            return values
        for i in np.flatnonzero(off):
            self._flag(joints[i], what, values[i], f"outside {limit} [{low[i]:.6g}, {high[i]:.6g}]",
                       f"sent {clamped[i]:.6g}")
        return np.where(off, clamped, values)

    def _count(self) -> None:
        self.checked += 1
        self.corrected += self._correcting
        self._correcting = False

    def motor(self, group: str, command: MotorCommand, period: float) -> MotorCommand:
        """``command`` for ``group`` with every invariant enforced (a new command; the input is not changed)."""
        bounds, sent, joints = self.bounds[group], self.sent[group], self.bounds[group].joints
        max_step = bounds.velocity * period
        # Fast path (the usual tick): every field inside its bounds at once (a NaN fails every comparison).
        values = np.array([command.p_des, command.v_des, command.kp, command.kd, command.t_ff], dtype=float)
        low, high = self._low[group], self._high[group]
        lower, upper = position_range(bounds, sent.p_des, values[2])
        np.maximum(lower, sent.p_des - max_step, out=low[0])
        np.minimum(upper, sent.p_des + max_step, out=high[0])
        if ((values >= low - EPSILON) & (values <= high + EPSILON)).all():
            self.sent[group] = Sent(values[0], values[2], values[3], values[4])
            self._count()
            return MotorCommand(values[0], values[1], values[2], values[3], values[4], mode=command.mode)
        zeros = np.zeros(len(joints))
        kp = self._finite(joints, "kp", np.asarray(command.kp, float), sent.kp)
        kp = self._clamp(joints, "kp", kp, zeros, bounds.kp, "configured kp (Nm/rad)")
        lower, upper = position_range(bounds, sent.p_des, kp)
        p_des = self._finite(joints, "p_des", np.asarray(command.p_des, float), sent.p_des)
        p_des = self._clamp(joints, "p_des", p_des, lower, upper, "joint limits (rad)")
        p_des = self._clamp(joints, "p_des step", p_des, sent.p_des - max_step, sent.p_des + max_step,
                            "last p_des ± v_max·period (rad)")
        v_des = self._finite(joints, "v_des", np.asarray(command.v_des, float), zeros)
        v_des = self._clamp(joints, "v_des", v_des, -bounds.velocity, bounds.velocity, "velocity limits (rad/s)")
        kd = self._finite(joints, "kd", np.asarray(command.kd, float), sent.kd)
        kd = self._clamp(joints, "kd", kd, zeros, bounds.kd, "configured kd (Nm·s/rad)")
        t_ff = self._finite(joints, "t_ff", np.asarray(command.t_ff, float), sent.t_ff)
        t_ff = self._clamp(joints, "t_ff", t_ff, -bounds.torque, bounds.torque, "torque limits (Nm)")
        self.sent[group] = Sent(p_des, kp, kd, t_ff)
        self._count()
        return MotorCommand(p_des, v_des, kp, kd, t_ff, mode=command.mode)

    def chassis(self, command: ChassisCommand | None, measured_steering: np.ndarray | None,
                period: float) -> ChassisCommand | None:
        """``command`` with the chassis invariants enforced; None (nothing sent) restarts from the measured angles."""
        if command is None:
            self.sent_steering = None
            return None
        bounds, joints = self.chassis_bounds, STEERING_JOINTS
        previous = self.sent_steering if self.sent_steering is not None else measured_steering
        limit = np.full(3, bounds.steering)
        fallback = np.zeros(3) if previous is None else np.asarray(previous, float)
        steering = self._finite(joints, "steering", np.asarray(command.steering, float), fallback)
        steering = self._clamp(joints, "steering", steering, -limit, limit, "steering range (rad)")
        if previous is not None:
            step = bounds.rate * period
            steering = self._clamp(joints, "steering step", steering, previous - step, previous + step,
                                   "last angle ± steering_rate·period (rad)")
        speed = np.full(3, bounds.wheel_speed)
        wheels = self._finite(joints, "wheel speed", np.asarray(command.wheel_speed, float), np.zeros(3))
        wheels = self._clamp(joints, "wheel speed", wheels, -speed, speed, "wheel speed limit (m/s)")
        self.sent_steering = steering
        self._count()
        return ChassisCommand(steering, wheels)

    def stroke(self, gripper: str, stroke_mm: float, period: float) -> float:
        """A gripper stroke (mm) inside the configured range and rate."""
        previous = self.sent_stroke.get(gripper)
        low, high = self.stroke_range
        value = float(stroke_mm)
        if not math.isfinite(value):
            fallback = previous if previous is not None else low
            self._flag(gripper, "stroke", value, "is not finite", f"sent {fallback:.6g}")
            value = fallback
        if previous is not None:
            step = self.stroke_rate * period
            low, high = max(low, previous - step), min(high, previous + step)
        if not low - EPSILON <= value <= high + EPSILON:
            clamped = min(max(value, low), high)
            self._flag(gripper, "stroke", value, f"outside [{low:.6g}, {high:.6g}] mm", f"sent {clamped:.6g}")
            value = clamped
        self.sent_stroke[gripper] = value
        self._count()
        return value
