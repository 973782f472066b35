"""The safety supervisor: from the measured state, the time, the driver's error codes and the ROS graph, it decides
per group what the controller and the chassis may do this tick (:mod:`r1_wbc.control.directives`). No ROS here.

**Safe states** per group, the most severe of its active reasons (:class:`SafeState`), and the directive each gives:

- ``hold`` → ``PAUSE``: the group holds its last commanded ``p_des`` (``v_des`` = 0), gravity feedforward at the
  last measured pose. Reason: feedback older than ``safety.feedback_timeout`` (50 ms).
- ``damped_hold``: as hold, with ``kp`` ramped to ``damped_kp_scale``·kp over ``gain_ramp_time``; ``kd`` and gravity
  kept (the arms have no brakes: torque is never removed). Reasons: feedback stale beyond ``feedback_lost_timeout``
  (the whole stack; ``PAUSE``), a driver error code (that group, latched until :meth:`Supervisor.reset` finds the
  driver reporting no error; ``STOP``), the emergency stop (every group, latched until reset; ``STOP``).
- ``yielded`` → ``YIELD``: another node publishes on this group's motor topic (seen on the ROS graph): we publish
  nothing for it (no fighting) until that node has been gone for ``foreign_command_quiet``, then hold from the
  measured pose, as a restarted node does.
- ``disabled`` → ``FOLLOW``: the driver's status lists the group's motors as disabled (codes 0 and 1, as before the
  driver enables them): reported, never latched; ``p_des`` follows the measured pose, targets are refused.
- ``stopped`` → ``STOP`` (full gains): the battery is critical (:mod:`r1_wbc.safety.battery`; torso, arms and the
  base, not the grippers): the motion ends along its jerk-limited stop, the group holds, new targets are refused,
  until the charge is back above the warning level.

Transient reasons (feedback) pause the group's motion, which resumes when they go; a target sent meanwhile is kept
and starts then. Feedback lost beyond ``feedback_lost_timeout`` (a driver restart) ends the motion instead: when
the feedback returns, the group holds where it is measured then (it may have sagged in the damped hold), its
``p_des`` moved there along a jerk-limited move. Latched reasons and yielding end the motion and refuse new
targets with the reason. A driver fault that the driver no longer reports is released by :meth:`Supervisor.reset`,
or (``safety.fault_release: quiet``) once the driver has reported no fault for ``fault_quiet_time``.

The chassis in hold or damped hold ramps to zero at its maximum deceleration and refuses twists; a gripper in a
safe state keeps its stroke (and refuses targets when the reason is latched). A target stream (:data:`STREAM_TARGETS`
or more targets of one kind for one group, each less than ``stream_timeout`` after the one before) that stops for
``stream_timeout`` is braked along the jerk-limited stop; one-shot targets, even a few in quick succession, are
approached to the end (the base has its own twist timeout). Targets of that kind stamped by their client within
``stream_timeout`` of the braked stream's last stamp arrived late, after the brake they would have prevented (a stall
of the client's link or of this process): they are refused (:meth:`Supervisor.check_target`); a client clock's
stamps count only as differences, so its clock need not be synchronised with ours.

Feedback age of a group: ``now − t_fresh``, where ``t_fresh`` is the arrival time (s, the controller's monotonic
clock) of its latest message whose latency (arrival − driver stamp) was within ``feedback_max_latency`` (the latency
counts only where ``clocks.driver_synchronised``; the state then carries it, else 0). Only groups that have
reported at least once are watched: a group the driver does not publish is missing, not lost. A threshold
counts as passed only once the loop has also run :data:`STALL_TICKS` ticks since that arrival, so a stall of this
process (which delays the loop and the processing of the feedback alike) is not mistaken for the driver's silence.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum

from r1_wbc.control.commands import CommandError
from r1_wbc.control.directives import RUN, Action, Directive
from r1_wbc.control.events import Event, Level
from r1_wbc.control.state import RobotState
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.driver_errors import DRIVER_ERRORS, faults
from r1_wbc.robot.driver_errors import disabled as disabled_joints
from r1_wbc.robot.model import MOTOR_GROUPS
from r1_wbc.safety.battery import BatteryMonitor

CHASSIS = "chassis"
GRIPPERS: tuple[str, ...] = ("left_gripper", "right_gripper")
WATCHED: tuple[str, ...] = (*MOTOR_GROUPS, CHASSIS)  # groups whose feedback is watched
SUPERVISED: tuple[str, ...] = (*MOTOR_GROUPS, CHASSIS, *GRIPPERS)
STALL_TICKS = 3  # ticks the loop must have run since the last fresh feedback before it counts as stale
STREAM_TARGETS = 3  # consecutive targets of one kind, each within stream_timeout of the last, that make a stream


class SafeState(str, Enum):
    OK = "ok"
    DISABLED = "disabled"
    STOPPED = "stopped"
    HOLD = "hold"
    DAMPED = "damped_hold"
    YIELDED = "yielded"


# Disabled motors outrank a battery stop: their p_des must follow the measured pose, or it would jump at the enable.
SEVERITY = {SafeState.OK: 0, SafeState.STOPPED: 1, SafeState.DISABLED: 2, SafeState.HOLD: 3, SafeState.DAMPED: 4,
            SafeState.YIELDED: 5}


def describe_errors(errors: Mapping[str, int]) -> str:
    """Driver error codes per joint in words (INTERFACE.md section 3), e.g. ``5 (excessive torque) on J2``."""
    return ", ".join(f"{code} ({DRIVER_ERRORS.get(code, 'unknown code')}) on {joint}" for joint, code in errors.items())


@dataclass
class FeedbackWatch:
    """Freshness of one group's feedback: arrival time (s) of the latest fresh message, ticks since then, the
    latency of the latest message (s) and the arrival time of the latest message seen (s)."""

    fresh_at: float
    ticks: int = 0
    latency: float = 0.0
    seen: float | None = None


@dataclass
class GroupSafety:
    """One group's safe state, its reasons (reason → state), the latched driver fault and the stream bookkeeping."""

    state: SafeState = SafeState.OK
    reasons: dict[str, SafeState] = field(default_factory=dict)
    fault: str = ""          # latched driver error (cleared by reset)
    errors: dict[str, int] = field(default_factory=dict)  # the faults the driver reports now (not "disabled")
    disabled: dict[str, int] = field(default_factory=dict)  # the joints the driver reports disabled now
    fault_free_since: float | None = None  # since when the driver reports no fault of a latched one
    foreign_at: float | None = None
    foreign: tuple[str, ...] = ()
    stream_at: float | None = None
    stream_kind: str = ""
    stream_count: int = 0    # consecutive targets of stream_kind, each within stream_timeout of the one before
    stream_stamp: float = 0.0  # the client's stamp of the stream's latest target (s, its clock; 0: none)
    braked_kind: str = ""    # the kind of the stream braked last, while its late targets are refused
    braked_stamp: float = 0.0  # the client's stamp of that stream's last target (s, its clock)

    @property
    def reason(self) -> str:
        return "; ".join(self.reasons)


@dataclass(frozen=True)
class Decision:
    """The directives of one tick (every supervised group) and the events of the decision."""

    directives: dict[str, Directive]
    events: tuple[Event, ...]


class Supervisor:
    """Watchdogs, fault latches and the emergency stop; :meth:`decide` once per tick."""

    def __init__(self, config: R1Config) -> None:
        self.config = config.safety
        self.groups = {group: GroupSafety() for group in SUPERVISED}
        self.watch: dict[str, FeedbackWatch] = {}
        self.estop: str = ""
        self.battery = BatteryMonitor(config.battery)

    # --- inputs -----------------------------------------------------------------------------------------

    def retune(self, config: R1Config) -> None:
        """Take the live keys of a new configuration: the battery levels."""
        self.battery.config = config.battery

    def engage_estop(self, source: str) -> Event:
        """Latch the emergency stop (``source`` says who asked); only :meth:`reset` releases it."""
        if self.estop:
            return Event(Level.INFO, "safety", f"{self.estop} already engaged")
        self.estop = f"emergency stop ({source})"
        return Event(Level.WARNING, "safety", f"{self.estop}: base ramps to zero, arms and torso in damped hold")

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
                remaining.append(f"{group}: the driver still reports {describe_errors(safety.errors)}")
            else:
                released.append(f"{group} {safety.fault}")
                safety.fault = ""
        message = "; ".join([f"released {r}" for r in released] + [f"not released: {r}" for r in remaining])
        return not remaining, message or "nothing to release"

    def check_target(self, group: str, kind: str, stamp: float) -> None:
        """Refuse a target of ``kind`` for ``group`` that the client stamped (``stamp``, s on its clock; 0: none)
        within ``stream_timeout`` of the last target of the stream of that kind braked for its silence: it belongs to
        that stream and came late."""
        safety = self.groups[group]
        if not stamp or kind != safety.braked_kind:
            return
        after = stamp - safety.braked_stamp
        if after <= self.config.stream_timeout:
            raise CommandError(f"{group} {kind} target refused: stamped {after:.3f} s after the last target of the "
                               f"stream braked for its silence, so it arrived late (a stream resumes with targets "
                               f"stamped more than {self.config.stream_timeout:g} s after that one)")

    def note_target(self, group: str, kind: str, now: float, stamp: float = 0.0) -> None:
        """A target of ``kind`` (e.g. "pose", "joints") for ``group`` (a motor group) was accepted at ``now``
        (s, monotonic), stamped ``stamp`` by its client (s, its clock; 0: none)."""
        safety = self.groups[group]
        continues = (kind == safety.stream_kind and safety.stream_at is not None
                     and now - safety.stream_at <= self.config.stream_timeout)
        safety.stream_count = safety.stream_count + 1 if continues else 1
        safety.stream_kind, safety.stream_at, safety.stream_stamp = kind, now, stamp
        if kind == safety.braked_kind:
            safety.braked_kind = ""

    # --- the decision -----------------------------------------------------------------------------------

    def age(self, group: str, now: float) -> float:
        """How old (s) the latest fresh feedback of ``group`` is, as the watchdog counts it."""
        watch = self.watch.get(group)
        return 0.0 if watch is None else max(now - watch.fresh_at, 0.0)

    def _observe_feedback(self, state: RobotState) -> None:
        for group in WATCHED:
            received = state.received.get(group)
            if received is None:  # never reported: missing, not watched
                self.watch.pop(group, None)
                continue
            watch = self.watch.setdefault(group, FeedbackWatch(received))
            watch.ticks += 1
            if received == watch.seen:
                continue
            watch.seen, watch.latency = received, state.latency.get(group, 0.0)
            if watch.latency <= self.config.feedback_max_latency:
                watch.fresh_at, watch.ticks = received, 0

    def _feedback_reasons(self, now: float) -> dict[str, tuple[str, SafeState]]:
        found = {}
        config = self.config
        for group, watch in self.watch.items():
            age = now - watch.fresh_at
            if age <= config.feedback_timeout or watch.ticks < STALL_TICKS:  # (the usual tick: nothing to say)
                continue
            safe = SafeState.DAMPED if age > config.feedback_lost_timeout else SafeState.HOLD
            late = watch.latency > config.feedback_max_latency
            found[group] = (f"{group} feedback {watch.latency:.3f} s late" if late else
                            f"{group} feedback {age:.3f} s old", safe)
        return found

    def decide(self, state: RobotState, now: float,
               foreign: Mapping[str, Sequence[str]] | None = None) -> Decision:
        """The directives for this tick at ``now`` (s, monotonic) from the measured ``state`` and ``foreign``: per
        motor group or the chassis, the other nodes that publish on its motor topic (the ROS graph)."""
        events: list[Event] = self.battery.assess(state.battery, now)
        battery = self.battery.status.reason
        self._observe_feedback(state)
        stale = self._feedback_reasons(now)
        lost = [why for why, safe in stale.values() if safe == SafeState.DAMPED]
        directives: dict[str, Directive] = {}
        for group, safety in self.groups.items():
            reported = state.driver_errors.get(group, {})
            safety.errors, disabled = faults(reported), disabled_joints(reported)
            if disabled != safety.disabled:
                events.append(Event(Level.INFO, group, f"the driver reports {describe_errors(disabled)}" if disabled
                                    else "the driver reports it enabled"))
                safety.disabled = disabled
            if safety.errors and not safety.fault:
                safety.fault = "driver error " + describe_errors(safety.errors)
                release = ("/r1_wbc/reset" if self.config.fault_release == "reset"
                           else f"{self.config.fault_quiet_time:g} s without it, or /r1_wbc/reset")
                events.append(Event(Level.ERROR, group, f"{safety.fault}: damped hold until {release}"))
            events += self._release_when_quiet(group, safety, now)
            others = tuple((foreign or {}).get(group, ()))
            if others:
                if others != safety.foreign:
                    events.append(Event(Level.WARNING, group, f"another node publishes its commands: "
                                                              f"{', '.join(others)}"))
                safety.foreign_at = now
            safety.foreign = others
            reasons: dict[str, SafeState] = {}
            latched = [why for why in (self.estop, safety.fault) if why]
            for why in latched:
                reasons[why] = SafeState.DAMPED
            battery_stop = bool(battery) and group not in GRIPPERS
            if battery_stop:
                reasons[battery] = SafeState.STOPPED
            if lost:
                reasons["feedback lost: " + ", ".join(lost)] = SafeState.HOLD if group in GRIPPERS else \
                    SafeState.DAMPED
            if group in stale:
                reasons[stale[group][0]] = stale[group][1]
            if safety.foreign_at is not None and now - safety.foreign_at < self.config.foreign_command_quiet:
                reasons["another node publishes commands for this group"] = SafeState.YIELDED
            if safety.disabled:
                reasons[f"the driver reports {describe_errors(safety.disabled)}"] = SafeState.DISABLED
            brake = False
            if safety.stream_count >= STREAM_TARGETS and now - safety.stream_at > self.config.stream_timeout:
                safety.stream_count = 0
                brake = True
                if safety.stream_stamp:
                    safety.braked_kind, safety.braked_stamp = safety.stream_kind, safety.stream_stamp
                events.append(Event(Level.WARNING, group, f"target stream silent for {now - safety.stream_at:.2f} s:"
                                                          " braking"))
            new = max(reasons.values(), key=SEVERITY.__getitem__, default=SafeState.OK)
            if new != safety.state:
                events.append(Event(Level.WARNING if new != SafeState.OK else Level.INFO, group,
                                    f"{safety.state.value} -> {new.value} ({'; '.join(reasons) or 'released'})"))
            safety.state, safety.reasons = new, reasons
            directives[group] = self._directive(safety, bool(latched), bool(latched) or battery_stop, brake)
        return Decision(directives, tuple(events))

    def _release_when_quiet(self, group: str, safety: GroupSafety, now: float) -> list[Event]:
        """With ``fault_release: quiet``, a latched fault goes once the driver has reported none for
        ``fault_quiet_time``."""
        if not safety.fault or safety.errors:
            safety.fault_free_since = None
            return []
        if safety.fault_free_since is None:
            safety.fault_free_since = now
        if self.config.fault_release != "quiet" or now - safety.fault_free_since < self.config.fault_quiet_time:
            return []
        released, safety.fault, safety.fault_free_since = safety.fault, "", None
        return [Event(Level.INFO, group, f"released {released}: the driver has reported no fault for "
                                         f"{self.config.fault_quiet_time:g} s")]

    @staticmethod
    def _directive(safety: GroupSafety, damped_latch: bool, latched: bool, brake: bool) -> Directive:
        """``damped_latch``: an e-stop or a driver fault holds the group; ``latched``: that or a critical battery."""
        state = safety.state
        if state == SafeState.OK:
            return Directive(brake=True) if brake else RUN
        reason = safety.reason
        if state == SafeState.YIELDED:
            return Directive(Action.YIELD, damped=damped_latch, refuse=reason, reason=reason)
        if state == SafeState.DISABLED:
            return Directive(Action.FOLLOW, refuse=reason, reason=reason)
        if latched:
            return Directive(Action.STOP, damped=state == SafeState.DAMPED, refuse=reason, reason=reason)
        return Directive(Action.PAUSE, damped=state == SafeState.DAMPED, reason=reason)
