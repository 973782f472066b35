"""The safety supervisor: it sits between the controller and the codec, so that faults, lost signals and bad
input never reach the motors. No ROS here: the node feeds it events and times, and publishes what it returns.

**Invariants** (:class:`OutputGuard`, checked independently by :func:`motor_violations` and
:func:`chassis_violations`), for every command sent to a motor, with ``dt`` the control period (s):

- every value finite;
- ``lower ≤ p_des ≤ upper`` (operational joint limits, rad) and ``|p_des(k) − p_des(k−1)| ≤ v_max·dt``;
- ``|v_des| ≤ v_max`` (rad/s), ``0 ≤ kp ≤ kp_cfg`` (Nm/rad), ``0 ≤ kd ≤ kd_cfg`` (Nm·s/rad), ``|t_ff| ≤ τ_max`` (Nm);
- chassis: ``|steering| ≤ steering_limit`` (±90°), ``|Δsteering| ≤ steering_rate·dt``, ``|wheel| ≤ max_wheel_speed``
  (m/s); gripper strokes inside the configured range (mm) and ``|Δstroke| ≤ stroke_rate·dt``.

A violation is corrected (a non-finite value is replaced by the last value sent, or 0 for velocities; anything
else is clamped) and reported once per episode (consecutive ticks with the same violation) with the joint, the
value and the limit.

**Safe states** per group, the most severe of its active reasons (:class:`SafeState`):

- ``hold``: the group holds its last commanded ``p_des`` (``v_des`` = 0), gravity feedforward at the last measured
  pose. Reason: feedback older than ``safety.feedback_timeout`` (50 ms).
- ``damped_hold``: as hold, with ``kp`` ramped to ``damped_kp_scale``·kp over ``gain_ramp_time``; ``kd`` and gravity
  kept (the arms have no brakes: torque is never removed). Reasons: feedback stale beyond
  ``feedback_lost_timeout`` (the whole stack), a driver error code (that group, latched until :meth:`Supervisor.reset`
  finds the driver reporting no error), the emergency stop (every group, latched until reset).
- ``yielded``: another node publishes on this group's motor topic: we publish nothing for it (no fighting) until it
  has been silent for ``foreign_command_quiet``, then hold from the measured pose, as a restarted node does.

Transient reasons (feedback) pause the group's motion, which resumes, re-planned from rest at the held ``p_des``,
when they go (``kp`` ramping back); a target sent meanwhile is kept and starts then. Latched reasons (and
yielding) end the motion and refuse new targets with the reason; on release ``p_des`` moves from where it was
held to the measured pose along a jerk-limited move while ``kp`` ramps back, so nothing yanks an arm that sagged.

The chassis in hold or damped hold ramps to zero at its maximum deceleration and refuses twists; a gripper in a
safe state keeps its stroke (and refuses targets when the reason is latched). A target stream
(:data:`STREAM_TARGETS` or more targets of one kind for one group, each less than ``stream_timeout`` after the one
before) that stops for ``stream_timeout`` brakes along the jerk-limited stop; one-shot targets, even a few in quick
succession, are approached to the end (the base has its own twist timeout).

Feedback age of a group: ``now − t_fresh``, where ``t_fresh`` is the receipt time (s) of its latest message whose
latency (receipt − driver stamp) was within ``feedback_max_latency``. A threshold counts as passed only once the
loop has also run :data:`STALL_TICKS` ticks since that receipt, so a stall of this process (which delays the loop
and the processing of the feedback alike) is not mistaken for the driver's silence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from r1_wbc.base.chassis import ChassisController
from r1_wbc.robot.config import R1Config
from r1_wbc.control.controller import StepResult, WholeBodyController
from r1_wbc.robot.driver_errors import DRIVER_ERRORS
from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS
from r1_wbc.control.state import ChassisCommand, MotorCommand, RobotState

CHASSIS = "chassis"
GRIPPERS: tuple[str, ...] = ("left_gripper", "right_gripper")
WATCHED: tuple[str, ...] = (*MOTOR_GROUPS, CHASSIS)  # groups whose feedback is watched
SUPERVISED: tuple[str, ...] = (*MOTOR_GROUPS, CHASSIS, *GRIPPERS)
STEERING_JOINTS: tuple[str, ...] = ("steer_fl", "steer_fr", "steer_rear")
EPSILON = 1e-9  # rounding allowance of the comparisons (rad, rad/s, Nm)
STALL_TICKS = 3  # ticks the loop must have run since the last fresh feedback before it counts as stale
STREAM_TARGETS = 3  # consecutive targets of one kind, each within stream_timeout of the last, that make a stream


class SafeState(str, Enum):
    OK = "ok"
    HOLD = "hold"
    DAMPED = "damped_hold"
    YIELDED = "yielded"


SEVERITY = {SafeState.OK: 0, SafeState.HOLD: 1, SafeState.DAMPED: 2, SafeState.YIELDED: 3}


@dataclass(frozen=True)
class GroupBounds:
    """The invariants of one motor group, per joint in driver order: positions (rad), the largest ``p_des`` step
    per tick ``v_max·dt`` (rad), velocities (rad/s), gains (Nm/rad, Nm·s/rad), torques (Nm)."""

    joints: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_step: np.ndarray
    velocity: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    torque: np.ndarray

    @classmethod
    def from_config(cls, config: R1Config, group: str) -> GroupBounds:
        section = config.group(group)
        velocity = section.array("velocity")
        return cls(GROUP_JOINTS[group], section.array("position_lower"), section.array("position_upper"),
                   velocity / config.control_rate_hz, velocity, section.array("kp"), section.array("kd"),
                   section.array("torque"))


@dataclass(frozen=True)
class ChassisBounds:
    """Chassis invariants: steering angle (rad) and its step per tick (rad), wheel speed (m/s)."""

    steering: float
    max_step: float
    wheel_speed: float

    @classmethod
    def from_config(cls, config: R1Config) -> ChassisBounds:
        chassis = config.chassis
        return cls(chassis.steering_limit, chassis.steering_rate / config.control_rate_hz, chassis.max_wheel_speed)


def motor_violations(bounds: GroupBounds, command: MotorCommand, previous_p_des: np.ndarray | None,
                     tolerance: float = EPSILON) -> list[str]:
    """The invariants ``command`` breaks (empty: none), given the ``p_des`` sent the tick before (None: first)."""
    problems = []
    for key in ("p_des", "v_des", "kp", "kd", "t_ff"):
        values = np.asarray(getattr(command, key), dtype=float)
        if not np.all(np.isfinite(values)):
            problems.append(f"{key} not finite: {values.tolist()}")
    if problems:
        return problems
    checks = (("p_des below lower limit", bounds.lower - command.p_des),
              ("p_des above upper limit", command.p_des - bounds.upper),
              ("|v_des| above v_max", np.abs(command.v_des) - bounds.velocity),
              ("kp negative", -command.kp), ("kp above configured", command.kp - bounds.kp),
              ("kd negative", -command.kd), ("kd above configured", command.kd - bounds.kd),
              ("|t_ff| above torque limit", np.abs(command.t_ff) - bounds.torque))
    if previous_p_des is not None:
        checks += (("|Δp_des| above v_max·dt", np.abs(command.p_des - previous_p_des) - bounds.max_step),)
    for what, excess in checks:
        for i in np.flatnonzero(excess > tolerance):
            problems.append(f"{bounds.joints[i]}: {what} by {excess[i]:.3g}")
    return problems


def chassis_violations(bounds: ChassisBounds, command: ChassisCommand, previous_steering: np.ndarray | None,
                       tolerance: float = EPSILON) -> list[str]:
    """The invariants a chassis command breaks (empty: none), given the steering angles sent before (None: first)."""
    steering, wheels = np.asarray(command.steering, float), np.asarray(command.wheel_speed, float)
    if not (np.all(np.isfinite(steering)) and np.all(np.isfinite(wheels))):
        return [f"chassis command not finite: {steering.tolist()} {wheels.tolist()}"]
    problems = [f"{STEERING_JOINTS[i]}: |angle| {steering[i]:.4f} beyond {bounds.steering}"
                for i in np.flatnonzero(np.abs(steering) - bounds.steering > tolerance)]
    problems += [f"{STEERING_JOINTS[i]}: |wheel speed| {wheels[i]:.4f} beyond {bounds.wheel_speed}"
                 for i in np.flatnonzero(np.abs(wheels) - bounds.wheel_speed > tolerance)]
    if previous_steering is not None:
        step = np.abs(steering - previous_steering) - bounds.max_step
        problems += [f"{STEERING_JOINTS[i]}: steering step {step[i] + bounds.max_step:.4f} beyond {bounds.max_step}"
                     for i in np.flatnonzero(step > tolerance)]
    return problems


@dataclass
class _Sent:
    """The last values sent to a motor group (what a non-finite value is replaced with)."""

    p_des: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    t_ff: np.ndarray


class OutputGuard:
    """Enforces the invariants on every outgoing command: corrects violations and reports each episode once.

    :meth:`reset` gives a group its starting ``p_des`` (the measured pose) before its first command. Call
    :meth:`end_tick` once per tick: a violation absent for a tick ends its episode. New episodes accumulate in
    :attr:`reports` (sentences naming the joint, the value and the limit) for the caller to log and clear.
    """

    def __init__(self, config: R1Config) -> None:
        self.bounds = {group: GroupBounds.from_config(config, group) for group in MOTOR_GROUPS}
        self.chassis_bounds = ChassisBounds.from_config(config)
        gripper = config.gripper
        self.stroke_range = (gripper.stroke_min_mm, gripper.stroke_max_mm)
        self.stroke_step = gripper.stroke_rate_mm_s / config.control_rate_hz
        self.sent: dict[str, _Sent] = {}
        # Bounds of [p_des, v_des, kp, kd, t_ff] per group (row 0, p_des, is rewritten each tick from the last sent).
        self._low = {g: np.array([b.lower, -b.velocity, 0.0 * b.kp, 0.0 * b.kd, -b.torque]) for g, b in
                     self.bounds.items()}
        self._high = {g: np.array([b.upper, b.velocity, b.kp, b.kd, b.torque]) for g, b in self.bounds.items()}
        self.sent_steering: np.ndarray | None = None
        self.sent_stroke: dict[str, float] = {}
        self.reports: list[str] = []
        self.episodes = 0
        self._active: set[tuple[str, str]] = set()
        self._seen: set[tuple[str, str]] = set()

    def reset(self, group: str, p_des: np.ndarray) -> None:
        bounds = self.bounds[group]
        zeros = np.zeros(len(bounds.joints))
        self.sent[group] = _Sent(np.clip(p_des, bounds.lower, bounds.upper), zeros, zeros.copy(), zeros.copy())

    def end_tick(self) -> None:
        self._active, self._seen = self._seen, set()

    def _flag(self, joint: str, what: str, value: float, limit: str, action: str) -> None:
        key = (joint, what)
        self._seen.add(key)
        if key not in self._active:
            self._active.add(key)
            self.episodes += 1
            self.reports.append(f"{joint}: {what} {value:.6g} {limit}: {action}")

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

    def motor(self, group: str, command: MotorCommand) -> MotorCommand:
        """``command`` for ``group`` with every invariant enforced (a new command; the input is not changed)."""
        bounds, sent, joints = self.bounds[group], self.sent[group], self.bounds[group].joints
        # Fast path (the usual tick): every field inside its bounds at once (a NaN fails every comparison).
        values = np.array([command.p_des, command.v_des, command.kp, command.kd, command.t_ff], dtype=float)
        low, high = self._low[group], self._high[group]
        np.maximum(bounds.lower, sent.p_des - bounds.max_step, out=low[0])
        np.minimum(bounds.upper, sent.p_des + bounds.max_step, out=high[0])
        if np.all((values >= low - EPSILON) & (values <= high + EPSILON)):
            self.sent[group] = _Sent(values[0], values[2], values[3], values[4])
            return MotorCommand(values[0], values[1], values[2], values[3], values[4], mode=command.mode)
        zeros = np.zeros(len(joints))
        p_des = self._finite(joints, "p_des", np.asarray(command.p_des, float), sent.p_des)
        p_des = self._clamp(joints, "p_des", p_des, bounds.lower, bounds.upper, "joint limits (rad)")
        p_des = self._clamp(joints, "p_des step", p_des, sent.p_des - bounds.max_step, sent.p_des + bounds.max_step,
                            "last p_des ± v_max·dt (rad)")
        v_des = self._finite(joints, "v_des", np.asarray(command.v_des, float), zeros)
        v_des = self._clamp(joints, "v_des", v_des, -bounds.velocity, bounds.velocity, "velocity limits (rad/s)")
        kp = self._finite(joints, "kp", np.asarray(command.kp, float), sent.kp)
        kp = self._clamp(joints, "kp", kp, zeros, bounds.kp, "configured kp (Nm/rad)")
        kd = self._finite(joints, "kd", np.asarray(command.kd, float), sent.kd)
        kd = self._clamp(joints, "kd", kd, zeros, bounds.kd, "configured kd (Nm·s/rad)")
        t_ff = self._finite(joints, "t_ff", np.asarray(command.t_ff, float), sent.t_ff)
        t_ff = self._clamp(joints, "t_ff", t_ff, -bounds.torque, bounds.torque, "torque limits (Nm)")
        self.sent[group] = _Sent(p_des, kp, kd, t_ff)
        return MotorCommand(p_des, v_des, kp, kd, t_ff, mode=command.mode)

    def chassis(self, command: ChassisCommand | None, measured_steering: np.ndarray | None) -> ChassisCommand | None:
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
            steering = self._clamp(joints, "steering step", steering, previous - bounds.max_step,
                                   previous + bounds.max_step, "last angle ± steering_rate·dt (rad)")
        speed = np.full(3, bounds.wheel_speed)
        wheels = self._finite(joints, "wheel speed", np.asarray(command.wheel_speed, float), np.zeros(3))
        wheels = self._clamp(joints, "wheel speed", wheels, -speed, speed, "wheel speed limit (m/s)")
        self.sent_steering = steering
        return ChassisCommand(steering, wheels)

    def stroke(self, gripper: str, stroke_mm: float) -> float:
        """A gripper stroke (mm) inside the configured range and rate."""
        previous = self.sent_stroke.get(gripper)
        low, high = self.stroke_range
        value = float(stroke_mm)
        if not math.isfinite(value):
            fallback = previous if previous is not None else low
            self._flag(gripper, "stroke", value, "is not finite", f"sent {fallback:.6g}")
            value = fallback
        if previous is not None:
            low, high = max(low, previous - self.stroke_step), min(high, previous + self.stroke_step)
        if not low - EPSILON <= value <= high + EPSILON:
            clamped = min(max(value, low), high)
            self._flag(gripper, "stroke", value, f"outside [{low:.6g}, {high:.6g}] mm", f"sent {clamped:.6g}")
            value = clamped
        self.sent_stroke[gripper] = value
        return value


@dataclass
class SafeOutput:
    """What one supervised tick sends: motor commands per group (None: yielded, send nothing), gripper strokes
    (mm), the chassis command (None: send nothing), and the controller's own step result."""

    commands: dict[str, MotorCommand | None]
    strokes_mm: dict[str, float]
    chassis: ChassisCommand | None
    result: StepResult


def _describe(errors: dict[str, int]) -> str:
    """Driver error codes per joint in words (INTERFACE.md section 3), e.g. ``5 (excessive torque) on J2``."""
    return ", ".join(f"{code} ({DRIVER_ERRORS.get(code, 'unknown code')}) on {joint}" for joint, code in errors.items())


@dataclass
class _Watch:
    """Freshness of one group's feedback: receipt time (s) of the latest fresh message, ticks since then."""

    fresh_at: float
    ticks: int = 0
    latency: float = 0.0


@dataclass
class _GroupSafety:
    state: SafeState = SafeState.OK
    reasons: dict[str, SafeState] = field(default_factory=dict)
    fault: str = ""          # latched driver error (cleared by reset)
    errors: dict[str, int] = field(default_factory=dict)  # what the driver reports now
    foreign_at: float | None = None
    stream_at: float | None = None
    stream_kind: str = ""
    stream_count: int = 0    # consecutive targets of stream_kind, each within stream_timeout of the one before
    stopped: bool = False    # its motion was ended (latched stop or yield), not just paused
    yielded: bool = False


class Supervisor:
    """Watchdogs, fault latches, the emergency stop and the output guard around one controller and chassis.

    Times are seconds on one clock (the node's ROS time). Per tick, :meth:`step` updates the safe states, applies
    their transitions to the controller and the chassis, steps both, and filters what they produce.
    """

    def __init__(self, controller: WholeBodyController, chassis: ChassisController, config: R1Config) -> None:
        self.controller = controller
        self.chassis = chassis
        self.config = config.safety
        self.dt = 1.0 / config.control_rate_hz
        self.guard = OutputGuard(config)
        self.groups = {group: _GroupSafety() for group in SUPERVISED}
        self.watch: dict[str, _Watch] = {}
        self.estop: str = ""
        self.events: list[str] = []  # sentences for the log (the caller clears them)
        self.gain_scale = {group: 1.0 for group in MOTOR_GROUPS}
        self._damped = {group: False for group in MOTOR_GROUPS}
        self._last_step: float | None = None

    # --- inputs -----------------------------------------------------------------------------------------

    def feedback(self, group: str, receipt: float, stamp: float) -> None:
        """A feedback message of ``group`` (of :data:`WATCHED`) received at ``receipt``, stamped ``stamp`` by the
        driver (0: no stamp). It counts as fresh when its latency is within ``feedback_max_latency``."""
        latency = receipt - stamp if stamp > 0.0 else 0.0
        watch = self.watch.get(group)
        if latency <= self.config.feedback_max_latency:
            if watch is None:
                self.watch[group] = _Watch(receipt, latency=latency)
            else:
                watch.fresh_at, watch.ticks, watch.latency = receipt, 0, latency
        elif watch is not None:
            watch.latency = latency

    def driver_status(self, group: str, errors: dict[str, int]) -> None:
        """The driver's error codes for ``group`` (of :data:`SUPERVISED`) now, per joint name (empty: no error)."""
        safety = self.groups[group]
        safety.errors = dict(errors)
        if errors and not safety.fault:
            safety.fault = "driver error " + _describe(errors)
            self.events.append(f"{group}: {safety.fault}: damped hold until /r1_wbc/reset")

    def engage_estop(self, source: str) -> str:
        """Latch the emergency stop (``source`` says who asked); only :meth:`reset` releases it."""
        if not self.estop:
            self.estop = f"emergency stop ({source})"
            self.events.append(f"{self.estop}: base ramps to zero, arms and torso in damped hold")
        return self.estop

    def target_accepted(self, group: str, kind: str, now: float) -> None:
        """A target of ``kind`` (e.g. "pose", "joints") for ``group`` (a motor group) was accepted at ``now``."""
        safety = self.groups[group]
        continues = (kind == safety.stream_kind and safety.stream_at is not None
                     and now - safety.stream_at <= self.config.stream_timeout)
        safety.stream_count = safety.stream_count + 1 if continues else 1
        safety.stream_kind, safety.stream_at = kind, now

    def foreign_command(self, group: str, now: float) -> None:
        """Another node published a command for ``group`` (a motor group or the chassis) at ``now``."""
        self.groups[group].foreign_at = now

    def reset(self) -> tuple[bool, str]:
        """Release the emergency stop and the driver faults the driver no longer reports; returns (everything
        released, what happened)."""
        released, remaining = [], []
        if self.estop:
            released.append(self.estop)
            self.estop = ""
        for group, safety in self.groups.items():
            if not safety.fault:
                continue
            if safety.errors:
                remaining.append(f"{group}: the driver still reports {_describe(safety.errors)}")
            else:
                released.append(f"{group} {safety.fault}")
                safety.fault = ""
        message = "; ".join([f"released {r}" for r in released] + [f"not released: {r}" for r in remaining])
        self.events.append(f"reset: {message or 'nothing to release'}")
        return not remaining, message or "nothing to release"

    # --- the tick ---------------------------------------------------------------------------------------

    def start(self, state: RobotState, now: float) -> None:
        """Start commanding: the controller holds the measured pose, the guard starts from it."""
        self.controller.start(state)
        for group in MOTOR_GROUPS:
            self.guard.reset(group, self.controller.q_c[group])
        for group in WATCHED:
            self.watch.setdefault(group, _Watch(now))

    def step(self, state: RobotState, now: float) -> SafeOutput:
        """One supervised tick at ``now`` (s) from the measured ``state`` (assembled)."""
        self._update(state, now)
        result = self.controller.step(state)
        commands: dict[str, MotorCommand | None] = {}
        # kp scale ramps linearly in time between 1 and damped_kp_scale over gain_ramp_time (a slow loop ramps no
        # slower); a tick's step is at most that of 0.1 s.
        elapsed = min(max(now - self._last_step, 0.0), 0.1) if self._last_step is not None else self.dt
        self._last_step = now
        rate = elapsed / self.config.gain_ramp_time * (1.0 - self.config.damped_kp_scale)
        for group in MOTOR_GROUPS:
            if self.groups[group].state == SafeState.YIELDED:
                commands[group] = None
                continue
            target = self.config.damped_kp_scale if self._damped[group] else 1.0
            scale = self.gain_scale[group]
            self.gain_scale[group] = scale = scale + float(np.clip(target - scale, -rate, rate))
            command = result.commands[group]
            scaled = MotorCommand(command.p_des, command.v_des, command.kp * scale, command.kd, command.t_ff,
                                  mode=command.mode)
            commands[group] = self.guard.motor(group, scaled)
        strokes = {gripper: self.guard.stroke(gripper, stroke) for gripper, stroke in result.strokes_mm.items()}
        chassis = None
        if self.groups[CHASSIS].state != SafeState.YIELDED and state.chassis is not None:
            chassis = self.chassis.step(state.chassis, now)
        chassis = self.guard.chassis(chassis, None if state.chassis is None else state.chassis.steering)
        self.guard.end_tick()
        return SafeOutput(commands, strokes, chassis, result)

    def age(self, group: str, now: float) -> float:
        """How old (s) the latest fresh feedback of ``group`` is, as the watchdog counts it."""
        watch = self.watch[group]
        return max(now - watch.fresh_at, 0.0)

    def _feedback_reasons(self, now: float) -> dict[str, tuple[str, SafeState]]:
        found = {}
        for group in WATCHED:
            watch = self.watch[group]
            watch.ticks += 1
            age = now - watch.fresh_at
            if watch.latency > self.config.feedback_max_latency:
                why = f"{group} feedback {watch.latency:.3f} s late"
            else:
                why = f"{group} feedback {age:.3f} s old"
            for timeout, safe in ((self.config.feedback_lost_timeout, SafeState.DAMPED),
                                  (self.config.feedback_timeout, SafeState.HOLD)):
                if age > timeout and watch.ticks >= STALL_TICKS:
                    found[group] = (why, safe)
                    break
        return found

    def _update(self, state: RobotState, now: float) -> None:
        stale = self._feedback_reasons(now)
        lost = [why for why, safe in stale.values() if safe == SafeState.DAMPED]
        for group, safety in self.groups.items():
            reasons: dict[str, SafeState] = {}
            latched = [why for why in (self.estop, safety.fault) if why]
            for why in latched:
                reasons[why] = SafeState.DAMPED
            if lost:
                reasons["feedback lost: " + ", ".join(lost)] = SafeState.HOLD if group in GRIPPERS else \
                    SafeState.DAMPED
            if group in stale:
                reasons[stale[group][0]] = stale[group][1]
            if safety.foreign_at is not None and now - safety.foreign_at < self.config.foreign_command_quiet:
                reasons["another node publishes commands for this group"] = SafeState.YIELDED
            if safety.stream_count >= STREAM_TARGETS and now - safety.stream_at > self.config.stream_timeout:
                safety.stream_count = 0
                self.controller.brake(group)
                self.events.append(f"{group}: target stream silent for {now - safety.stream_at:.2f} s: braking")
            new = max(reasons.values(), key=SEVERITY.__getitem__, default=SafeState.OK)
            if new != safety.state:
                self.events.append(f"{group}: {safety.state.value} -> {new.value} ({'; '.join(reasons) or 'released'})")
            safety.state, safety.reasons = new, reasons
            self._apply(group, safety, bool(latched), state)

    def _apply(self, group: str, safety: _GroupSafety, latched: bool, state: RobotState) -> None:
        """Bring the controller (or the chassis) to ``safety.state``; idempotent, called every tick.

        Latched reasons (e-stop, driver fault) and yielding end the group's motion; transient ones (stale or lost
        feedback) pause it, and it resumes when they go. Leaving a latched stop re-holds at the measured pose,
        leaving a yield starts over from it."""
        new = safety.state
        if latched or new == SafeState.YIELDED:
            self.controller.locked[group] = "; ".join(safety.reasons)
        else:  # a transient reason refuses nothing: a target sent meanwhile starts when the motion resumes
            self.controller.locked.pop(group, None)
        if group == CHASSIS:
            if new != SafeState.OK:
                self.chassis.stop("; ".join(safety.reasons))
            elif self.chassis.locked is not None:
                self.chassis.release()
            return
        if group in GRIPPERS:
            if new != SafeState.OK and not safety.stopped:
                self.controller.hold_stroke(group)
            safety.stopped = new != SafeState.OK
            return
        controller = self.controller
        if new == SafeState.YIELDED:
            if not safety.stopped:
                controller.safe_hold(group)
            safety.stopped = safety.yielded = True
            return
        if safety.yielded:  # back from another node's commands: start over from the measured pose
            controller.hold_measured(group, state)
            self.guard.reset(group, controller.q_c[group])
            self.gain_scale[group] = self.config.damped_kp_scale if new == SafeState.DAMPED else 1.0
            safety.yielded, safety.stopped = False, latched
        elif latched and not safety.stopped:
            controller.safe_hold(group)
            safety.stopped = True
        elif new != SafeState.OK and not safety.stopped and group not in controller.frozen:
            controller.freeze(group)
        elif new == SafeState.OK and safety.stopped:
            controller.rehold(group, state)
            safety.stopped = False
        elif new == SafeState.OK:
            controller.unfreeze(group)
        self._damped[group] = new == SafeState.DAMPED

    # --- reporting --------------------------------------------------------------------------------------

    def report(self, now: float) -> dict[str, str]:
        """Key/values of the supervisor for the status: per group its safe state and reasons, feedback ages,
        the e-stop, the guard's violation count."""
        values = {"estop": self.estop or "released", "violations": str(self.guard.episodes)}
        for group, safety in self.groups.items():
            values[f"{group}.state"] = safety.state.value
            if safety.reasons:
                values[f"{group}.reason"] = "; ".join(safety.reasons)
            if safety.fault:
                values[f"{group}.driver_error"] = safety.fault
            if group in self.watch:
                values[f"{group}.feedback_age_s"] = f"{self.age(group, now):.3f}"
        return values
