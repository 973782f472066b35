"""The deterministic in-process rig: the supervised tick in closed loop with the MuJoCo plant, one control tick at a
time, on a simulated clock (no ROS, no threads, no scheduling noise).

Each :meth:`Rig.tick` delivers the plant's feedback (except from the groups in :attr:`Rig.silent`, a driver that
stopped publishing), runs :meth:`SupervisedTick.step` with the commands queued by :meth:`Rig.queue`, checks every
command that comes out against the invariants, sends it to the plant and advances the physics by one period.
The controller's values and the simulator's own (:mod:`r1_wbc.sim.driver_values`) meet only in the conversions
here, where the ROS stack would put the two codecs and the wire.
"""

from __future__ import annotations

import invariants
import numpy as np

from r1_wbc.control.commands import Command
from r1_wbc.control.events import Event
from r1_wbc.control.state import (BatteryReading, ChassisCommand, ChassisFeedback, ImuReading, JointFeedback,
                                  MotorCommand, RobotState)
from r1_wbc.robot.config import R1Config, load_config
from r1_wbc.robot.model import MOTOR_GROUPS, RobotModel
from r1_wbc.safety.supervisor import CHASSIS, SafeState
from r1_wbc.safety.tick import Outcome, SupervisedTick
from r1_wbc.sim.config import SimConfig, load_sim_config
from r1_wbc.sim.driver_values import JointReadings, ModuleReadings, ModuleTargets, MotorTarget
from r1_wbc.sim.plant import R1Plant

ROBOT = RobotModel()
CONFIG = load_config(model=ROBOT)
GRIPPERS = ("left_gripper", "right_gripper")


def motor_target(command: MotorCommand) -> MotorTarget:
    return MotorTarget(command.p_des, command.v_des, command.kp, command.kd, command.t_ff, command.mode)


def module_targets(command: ChassisCommand) -> ModuleTargets:
    return ModuleTargets(command.steering, command.wheel_speed)


def joint_feedback(readings: JointReadings) -> JointFeedback:
    return JointFeedback(readings.position, readings.velocity, readings.effort, readings.stamp)


def chassis_feedback(readings: ModuleReadings) -> ChassisFeedback:
    return ChassisFeedback(readings.steering, readings.wheel_speed, readings.stamp)


class Rig:
    """Controller, chassis, supervisor and guard (:class:`SupervisedTick`) in closed loop with the plant.

    :attr:`sent` keeps every motor command per group and :attr:`stamps` the time of each, :attr:`velocity` the
    plant's joint velocities at each tick (rad/s, per group), :attr:`events` every event, :attr:`violations` every
    invariant a command broke."""

    def __init__(self, config: R1Config = CONFIG, period: float | None = None, latency: float = 0.0,
                 silent: set[str] | None = None, sim_config: SimConfig | None = None) -> None:
        self.config = config
        self.period = period if period is not None else 1.0 / config.control_rate_hz
        self.plant = R1Plant(ROBOT, sim_config or load_sim_config())
        self.state = RobotState(ROBOT)
        self.core = SupervisedTick(ROBOT, config)
        self.controller, self.chassis, self.supervisor = self.core.controller, self.core.chassis, self.core.supervisor
        # The invariants' limits from the config's data and the URDF file, not from the guard's objects.
        data = invariants.CONFIG_FILE if config is CONFIG else config.model_dump()
        self.limits = invariants.load_limits(data)
        self.chassis_limits = invariants.load_chassis_limits(data)
        self.now = 100.0
        self.silent: set[str] = set(silent or ())  # groups whose feedback is not delivered
        self.disabled: set[str] = set()  # groups whose motors the driver has off (the plant gets no torque)
        self.driver_errors: dict[str, dict[str, int]] = {}
        self.latency = latency  # s between a feedback message's stamp and its arrival
        self.sent: dict[str, list[MotorCommand]] = {g: [] for g in MOTOR_GROUPS}
        self.stamps: dict[str, list[float]] = {g: [] for g in MOTOR_GROUPS}  # when each command was sent (s)
        self.velocity: dict[str, list[np.ndarray]] = {g: [] for g in MOTOR_GROUPS}
        self.chassis_sent: list[ChassisCommand] = []
        self.events: list[Event] = []
        self.violations: list[str] = []
        self.foreign: dict[str, tuple[str, ...]] = {}
        self._queued: list[Command] = []
        self._steering: np.ndarray | None = None
        self.feed()
        self.state.assemble()
        self.core.start(self.state, self.now)
        self._start_pose = {g: self.state.position(g).copy() for g in MOTOR_GROUPS}

    def feed(self) -> None:
        """Deliver the plant's feedback, chassis IMU and battery report, stamped and received now (the groups in
        :attr:`silent`, and the IMU and battery when ``"imu"`` or ``"battery"`` is among them, send nothing)."""
        for group in MOTOR_GROUPS:
            if group not in self.silent:
                readings = self.plant.joint_feedback(group, self.now - self.latency)
                self.state.update_joints(group, joint_feedback(readings), self.now, self.latency)
        for gripper in GRIPPERS:
            if gripper not in self.silent:
                self.state.update_stroke(gripper, self.plant.stroke_mm[gripper], self.now)
        if CHASSIS not in self.silent:
            feedback = chassis_feedback(self.plant.chassis_feedback(self.now - self.latency))
            if self.state.update_chassis(feedback, self.now, self.latency):
                self.chassis.update_odometry(feedback)
        for group in (*MOTOR_GROUPS, CHASSIS, *GRIPPERS):
            self.state.update_driver_status(group, self.driver_errors.get(group, {}))
        if "imu" not in self.silent:  # the chassis IMU, mounted as base_link
            self.state.imu = ImuReading(self.plant.base_orientation(), self.now)
        if "battery" not in self.silent:
            plant = self.plant
            self.state.battery = BatteryReading(plant.battery_voltage(), plant.battery_current(),
                                                plant.state_of_charge(), self.now)

    def queue(self, command: Command) -> None:
        """Apply ``command`` in the next tick."""
        self._queued.append(command)

    def command(self, command: Command) -> Outcome:
        """Apply ``command`` in a tick of its own; returns what became of it."""
        self.queue(command)
        return self.tick()[0]

    def tick(self, count: int = 1, feed: bool = True, period: float | None = None) -> tuple[Outcome, ...]:
        """``count`` control ticks, each ``period`` s after the one before (the rig's period by default: a longer one
        is a late tick): the plant runs for the period under the commands last sent, then the tick (``feed``: the
        feedback is delivered first). Returns the first tick's command outcomes."""
        outcomes: tuple[Outcome, ...] = ()
        period = self.period if period is None else period
        for index in range(count):
            self.plant.step(max(round(period / self.plant.model.opt.timestep), 1))
            self.now += period
            for group in MOTOR_GROUPS:
                self.velocity[group].append(self.plant.joint_feedback(group, self.now).velocity.copy())
            if feed:
                self.feed()
            self.state.assemble()
            commands, self._queued = self._queued, []
            output = self.core.step(self.state, self.now, period, commands, self.foreign)
            outcomes = output.outcomes if index == 0 else outcomes
            self.events += output.events
            for group, command in output.commands.items():
                if command is None:
                    continue
                # The first command's step counts from the pose measured at start, as the guard's does.
                previous = self.sent[group][-1].p_des if self.sent[group] else self._start_pose[group]
                self.violations += invariants.violations(
                    self.limits[group], {key: getattr(command, key) for key in invariants.FIELDS}, previous, period)
                self.sent[group].append(command)
                self.stamps[group].append(self.now)
                if group in self.disabled:  # the driver's motors are off: no torque, whatever we send
                    zeros = np.zeros(len(command.p_des))
                    command = MotorCommand(command.p_des, zeros, zeros, zeros, zeros)
                self.plant.set_motor_command(group, motor_target(command))
            if output.chassis is not None:
                self.violations += invariants.chassis_violations(self.chassis_limits, output.chassis.steering,
                                                                 output.chassis.wheel_speed, self._steering, period)
                self.plant.set_chassis_command(module_targets(output.chassis))
                self.chassis_sent.append(output.chassis)
            self._steering = None if output.chassis is None else output.chassis.steering
            for gripper, stroke in output.strokes_mm.items():
                self.plant.set_stroke_target(gripper, stroke)
        return outcomes

    def hand_z(self, arm: str = "left_arm") -> float:
        return float(self.plant.body_pose(f"{arm.split('_')[0]}_gripper_link")[0][2])

    def safe(self, group: str) -> SafeState:
        return self.supervisor.groups[group].state

    def event_texts(self) -> list[str]:
        return [str(event) for event in self.events]


def ready(config: R1Config = CONFIG) -> Rig:
    rig = Rig(config)
    rig.tick(20)
    return rig
