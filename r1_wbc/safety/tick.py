"""The supervised control tick: the one place where supervisor, controller, chassis and output guard meet.

Each tick, in this order (control flows one way; every step returns values):

1. the safety commands of the tick's queue take effect (emergency stop, reset);
2. :meth:`Supervisor.decide` turns the measured state, the time and the ROS graph into per-group directives;
3. the user commands of the queue are applied under those directives (refused ones get their reason back);
4. :meth:`WholeBodyController.step` and :meth:`ChassisController.step` produce commands for the real ``period``:
   the controller gets the odometry's base pose, and whether hand targets may move the base (``/r1_wbc/
   base_follows_hands`` on, the base running, host-driven and no user twist within ``chassis.command_timeout``); the
   twist its IK asks of the base goes into the chassis path like any other (its end, a zero twist), and a hand held
   in the world limits the share of the chassis twist taken;
5. :class:`OutputGuard` checks every command against the invariants, correcting and reporting what breaks them.

The ROS node (``ros/controller_node.py``) only decodes messages into state and commands, calls :meth:`step` from its
loop thread and encodes what comes back; the in-process rigs of the tests and benchmarks call the same :meth:`step`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from r1_wbc.base.chassis import ChassisController
from r1_wbc.base.remote import stick_twist
from r1_wbc.control.commands import (BaseAccelerationLimits, BaseBrake, BaseFollowsHands, BaseTwist, Command,
                                     CommandError, EmergencyStop, JointTarget, PoseRequest, RemoteSignal, Retune,
                                     SafetyReset, TorsoTwist)
from r1_wbc.control.controller import MAX_PERIOD, WholeBodyController
from r1_wbc.control.directives import RUN, Directive
from r1_wbc.control.events import Event, Level
from r1_wbc.control.state import ChassisCommand, MotorCommand, RobotState
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import MOTOR_GROUPS, RobotModel
from r1_wbc.safety.guard import OutputGuard
from r1_wbc.safety.supervisor import CHASSIS, Supervisor

CHASSIS_COMMANDS = (BaseTwist, BaseAccelerationLimits, BaseBrake)


@dataclass(frozen=True)
class Outcome:
    """What became of one command: accepted or refused, and a sentence saying so (the reason, when refused);
    ``warning``: accepted with a change the user should know of (a twist clamped to the limits)."""

    accepted: bool
    message: str
    warning: bool = False


@dataclass(frozen=True)
class TickOutput:
    """What one supervised tick sends: motor commands per group (None: yielded, send nothing), gripper strokes
    (mm), the chassis command (None: send nothing), one :class:`Outcome` per queued command (in order), the
    tick's directives and its events."""

    commands: dict[str, MotorCommand | None]
    strokes_mm: dict[str, float]
    chassis: ChassisCommand | None
    outcomes: tuple[Outcome, ...]
    directives: dict[str, Directive]
    events: tuple[Event, ...]


class SupervisedTick:
    """Controller, chassis, supervisor and guard of one robot; :meth:`start`, then :meth:`step` every tick."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        self.robot = robot
        self.config = config
        self.controller = WholeBodyController(robot, config)
        self.chassis = ChassisController(config, robot, self.controller.dynamics)
        self.supervisor = Supervisor(config)
        self.guard = OutputGuard(config)
        self.directives: dict[str, Directive] = {}
        self._yielded: set[str] = set()
        self.remote_mode = 0  # the /controller mode last heard (0: none yet)
        self._gain_bounds_pending = False  # the guard's gain bounds wait for the end of the controller's gain ramps
        self.base_follows_hands = config.chassis.follows_hands
        self._user_twist_at = -np.inf  # when a twist of the user's (a topic, the sticks) was last taken (s)
        self.hands_drive_base = False  # this tick's chassis twist comes from hand targets (the base in the IK)

    @property
    def started(self) -> bool:
        return self.controller.started

    def ready(self, state: RobotState) -> bool:
        """Whether the feedback of torso and both arms has arrived (their loads depend on one another: they start
        together; grippers and the chassis start on their own feedback)."""
        return all(group in state.joints for group in MOTOR_GROUPS)

    def start(self, state: RobotState, now: float) -> None:
        """Start commanding (``state`` assembled and :meth:`ready`): hold the measured pose."""
        self.controller.start(state)
        for group in MOTOR_GROUPS:
            self.guard.restart(group, self.controller.q_c[group])

    def before_start(self, commands: Sequence[Command], state: RobotState, now: float) -> tuple[Outcome, ...]:
        """Outcomes for commands that arrive before :meth:`start`: the e-stop latches, the chassis settings (brake,
        remote mode, acceleration limits) are kept, targets are refused."""
        outcomes = []
        for command in commands:
            if isinstance(command, EmergencyStop):
                outcomes.append(Outcome(True, str(self.supervisor.engage_estop(command.source))))
            elif isinstance(command, (BaseBrake, RemoteSignal, BaseAccelerationLimits)):
                outcomes.append(self._apply(command, state, now, {}))
            elif isinstance(command, Retune):
                outcomes.append(self.retune(command))
            else:
                outcomes.append(Outcome(False, "not commanding yet: waiting for driver feedback"))
        return tuple(outcomes)

    def step(self, state: RobotState, now: float, period: float, commands: Sequence[Command] = (),
             foreign: Mapping[str, Sequence[str]] | None = None) -> TickOutput:
        """One supervised tick at ``now`` (s, monotonic), ``period`` s after the previous one, from the measured
        ``state`` (assembled), applying the queued ``commands``; ``foreign``: per motor group or the chassis, the
        other nodes publishing on its motor topic."""
        period = min(max(period, 0.0), MAX_PERIOD)
        events: list[Event] = []
        outcomes: dict[int, Outcome] = {}
        for index, command in enumerate(commands):
            if isinstance(command, EmergencyStop):
                event = self.supervisor.engage_estop(command.source)
                events.append(event)
                outcomes[index] = Outcome(True, event.text)
            elif isinstance(command, SafetyReset):
                released, message = self.supervisor.reset()
                events.append(Event(Level.INFO if released else Level.WARNING, "safety", f"reset: {message}"))
                outcomes[index] = Outcome(released, message)
            elif isinstance(command, Retune):
                outcomes[index] = self.retune(command)
        decision = self.supervisor.decide(state, now, foreign)
        self.directives = directives = decision.directives
        events += decision.events
        base_pose = self._base_pose_now(state, now)
        for index, command in enumerate(commands):
            if index not in outcomes:
                outcomes[index] = self._apply(command, state, now, directives, base_pose)
        chassis_directive = directives.get(CHASSIS, RUN)
        base_free = (self.base_follows_hands and state.chassis is not None and chassis_directive.running
                     and not self.chassis.remote and now - self._user_twist_at > self.config.chassis.command_timeout)
        # The base's acceleration from the chassis ramp as the last tick left it (the chassis steps below).
        twist = self.chassis.odometry.twist
        output = self.controller.step(state, now, period, directives, self.chassis.base_acceleration, base_pose,
                                      base_free, np.array([twist.vx, twist.vy, twist.omega]))
        events += output.events
        if output.base_twist is not None:
            self.chassis.command_twist(*output.base_twist, now)
            self.hands_drive_base = True
        elif self.hands_drive_base:  # the hand targets' stream ended, or base motion for them: the base stops
            if now - self._user_twist_at > self.config.chassis.command_timeout:  # unless a user's twist took over
                self.chassis.command_twist(0.0, 0.0, 0.0, now)
            self.hands_drive_base = False
        if self._gain_bounds_pending and not self.controller.gains_ramping:
            self._gain_bounds_pending = False
            for group in MOTOR_GROUPS:
                section = self.config.group(group)
                self.guard.set_gain_bounds(group, section.array("kp"), section.array("kd"))
        guarded: dict[str, MotorCommand | None] = {}
        for group, command in output.commands.items():
            if command is None:
                self._yielded.add(group)
                guarded[group] = None
                continue
            if group in self._yielded:  # back from a yield: the step counts from the measured pose
                self._yielded.discard(group)
                self.guard.restart(group, state.position(group))
            guarded[group] = self.guard.motor(group, command, period)
        strokes = {gripper: self.guard.stroke(gripper, stroke, period)
                   for gripper, stroke in output.strokes_mm.items()}
        chassis = None
        if state.chassis is not None:
            chassis = self.chassis.step(state.chassis, now, period, chassis_directive, state.q, output.base_limit)
        chassis = self.guard.chassis(chassis, None if state.chassis is None else state.chassis.steering, period)
        events += [Event(Level.WARNING, "safety", f"corrected an outgoing command: {report}")
                   for report in self.guard.end_tick()]
        return TickOutput(guarded, strokes, chassis, tuple(outcomes[i] for i in range(len(commands))),
                          directives, tuple(events))

    def retune(self, command: Retune) -> Outcome:
        """Take a new configuration that differs in live keys only: the controller ramps its gains to the new ones
        (until the ramps end, the output guard bounds kp and kd by the larger of its bounds so far and the new
        values, which covers every gain on the way; then by the new values); the chassis takes its new limits at
        once, the stick mapping (read from :attr:`config` at each report) and the battery levels too."""
        for group in MOTOR_GROUPS:
            bounds, new = self.guard.bounds[group], command.config.group(group)
            self.guard.set_gain_bounds(group, np.maximum(bounds.kp, new.array("kp")),
                                       np.maximum(bounds.kd, new.array("kd")))
        self._gain_bounds_pending = True
        self.config = command.config
        self.controller.retune(command.config)
        self.chassis.retune(command.config.chassis)
        self.supervisor.retune(command.config)
        return Outcome(True, f"parameters applied: {', '.join(command.keys)}")

    def _base_pose_now(self, state: RobotState, now: float) -> np.ndarray:
        """The base's pose in odom at ``now`` (4×4): the odometry's latest, advanced under its twist by the age of the
        chassis feedback it was integrated from (since it arrived, plus its latency where the clocks are
        synchronised)."""
        odometry = self.chassis.odometry
        if state.chassis is None:  # (with the chassis feedback, its arrival and latency are recorded)
            return odometry.pose()
        return odometry.predicted(now - state.received["chassis"] + state.latency["chassis"])

    def _apply(self, command: Command, state: RobotState, now: float, directives: Mapping[str, Directive],
               base_pose: np.ndarray | None = None) -> Outcome:
        try:
            if isinstance(command, RemoteSignal):
                change, clamped = self._apply_remote(command, now, directives.get(CHASSIS, RUN))
                return Outcome(True, change or clamped, warning=not change and bool(clamped))
            if isinstance(command, BaseFollowsHands):
                self.base_follows_hands = command.enabled
                return Outcome(True, "hand targets in odom move the base" if command.enabled else
                               "hand targets do not move the base")
            if isinstance(command, CHASSIS_COMMANDS):
                message = self._apply_chassis(command, now, directives.get(CHASSIS, RUN))
                if isinstance(command, BaseTwist):
                    self._user_twist_at = now
                    return Outcome(True, message, warning=bool(message))
            else:
                target = _target_kind(command)
                if target:
                    self.supervisor.check_target(*target, command.stamp)
                message = self.controller.apply(command, state, directives, now, base_pose)
                if target:
                    self.supervisor.note_target(*target, now, command.stamp)
        except CommandError as exc:
            return Outcome(False, str(exc))
        return Outcome(True, message)

    def _apply_chassis(self, command: BaseTwist | BaseAccelerationLimits | BaseBrake, now: float,
                       directive: Directive) -> str:
        chassis = self.chassis
        if isinstance(command, BaseBrake):
            chassis.set_brake(command.enabled)
            return f"brake mode {'on' if command.enabled else 'off'}"
        if isinstance(command, BaseTwist) and chassis.remote:
            raise CommandError(f"{command.source}: host twist ignored: the remote controller drives the base "
                               f"(/controller mode 2, {chassis.driven_by})")
        if not directive.running:
            what = "base twist" if isinstance(command, BaseTwist) else "chassis acceleration limits"
            raise CommandError(f"{what} refused: {directive.reason}")
        if isinstance(command, BaseAccelerationLimits):
            chassis.set_acceleration_limits(command.ax, command.ay, command.ayaw)
            return f"chassis acceleration limits {[command.ax, command.ay, command.ayaw]}"
        try:
            return chassis.command_twist(command.vx, command.vy, command.omega, now)
        except CommandError as exc:
            raise CommandError(f"{command.source}: {exc}") from None

    def _apply_remote(self, signal: RemoteSignal, now: float, directive: Directive) -> tuple[str, str]:
        """A ``/controller`` report: the mode it gives, and in mode 2 (with ``remote.drive_chassis``) the sticks'
        twist for the chassis path; returns the change of mode and the twist's clamping in words ("": none). Sticks
        at centre ask for nothing, so a refusal (the base in a safe stop) is raised only for a deflected stick."""
        chassis = self.chassis
        self.remote_mode = signal.mode
        changed = signal.active != chassis.remote
        chassis.set_remote(signal.active)
        message = ""
        if changed and signal.active:
            message = ("remote controller drives the chassis (mode 2): the base follows the sticks, host twists are "
                       "ignored" if chassis.follows_sticks else
                       "remote controller drives the chassis (mode 2): not commanding it")
        elif changed:
            message = "host drives the chassis again (mode 5)" + (
                "" if chassis.follows_sticks else ": resuming from zero speed")
        if not (signal.active and chassis.follows_sticks):
            return message, ""
        twist = stick_twist(signal.axes, self.config.remote)
        if not directive.running:
            if np.any(twist):
                raise CommandError(f"stick driving refused: {directive.reason}")
            return message, ""
        self._user_twist_at = now
        return message, chassis.command_twist(*twist, now)


def _target_kind(command: Command) -> tuple[str, str] | None:
    """(group, kind) of a motion target whose stream the supervisor watches; None for other commands."""
    if isinstance(command, PoseRequest):
        return command.arm, "pose"
    if isinstance(command, JointTarget):
        return command.group, "joints"
    if isinstance(command, TorsoTwist):
        return "torso", "twist"
    return None
