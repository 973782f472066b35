"""WholeBodyController: the modes and the per-tick step from measured state to motor commands.

Modes (per arm; the torso always holds in this version):

- **hold**: ``p_des`` = the pose measured on entering hold, ``v_des`` = 0, configured ``kp``/``kd``,
  ``t_ff`` = g(q) at the measured configuration;
- **free-drive**: ``kp`` = 0, ``kd`` = the configured free-drive damping, ``p_des`` = the measured pose,
  ``t_ff`` = g(q), so the arm floats under a hand. Leaving it re-holds where the arm is.

Every transition keeps ``p_des`` and ``t_ff`` continuous: hold captures the measured pose, which is what
free-drive was sending as ``p_des``, and ``t_ff`` is g(q) of the same measured state in both. A t_ff beyond a
torque limit is clamped and reported in :attr:`StepResult.clamped`, never sent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from r1_wbc.config import R1Config
from r1_wbc.dynamics import Payload, RigidBodyDynamics
from r1_wbc.model import ARMS, MOTOR_GROUPS, RobotModel
from r1_wbc.state import MotorCommand, RobotState


class Mode(str, Enum):
    HOLD = "hold"
    FREE_DRIVE = "free_drive"


@dataclass
class StepResult:
    """Motor commands per group (driver order) and the feedforward clamps of this tick (joint → (asked, sent))."""

    commands: dict[str, MotorCommand]
    clamped: dict[str, tuple[float, float]] = field(default_factory=dict)


class WholeBodyController:
    """Modes and motor commands for torso and arms; one :meth:`step` per control tick."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        self.robot = robot
        self.config = config
        self.dynamics = RigidBodyDynamics(robot, {g: config.group(g).array("torque") for g in MOTOR_GROUPS})
        for arm, payload in config.payloads.items():
            self.dynamics.set_payload(arm, Payload(payload.mass, tuple(payload.com)))
        self.modes: dict[str, Mode] = {group: Mode.HOLD for group in MOTOR_GROUPS}
        self.hold_pose: dict[str, np.ndarray] = {}
        self.kp = {g: config.group(g).array("kp") for g in MOTOR_GROUPS}
        self.kd = {g: config.group(g).array("kd") for g in MOTOR_GROUPS}
        self.free_drive_kd = {arm: config.group(arm).array("free_drive_kd") if config.group(arm).free_drive_kd
                              else np.zeros(robot.group_size(arm)) for arm in ARMS}
        self._zeros = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self.started = False

    def start(self, state: RobotState) -> None:
        """Enter hold for every group at the measured pose (the first command must not move the robot)."""
        for group in MOTOR_GROUPS:
            self.hold_pose[group] = state.position(group).copy()
            self.modes[group] = Mode.HOLD
        self.started = True

    def set_mode(self, arm: str, mode: Mode, state: RobotState) -> str:
        """Switch ``arm`` to ``mode``; returns a sentence for the log. Entering hold captures the measured pose."""
        if arm not in ARMS:
            raise ValueError(f"unknown arm {arm!r}; arms: {', '.join(ARMS)}")
        previous = self.modes[arm]
        if mode == Mode.HOLD:
            self.hold_pose[arm] = state.position(arm).copy()
        self.modes[arm] = mode
        return f"{arm}: {previous.value} -> {mode.value}"

    def set_payload(self, arm: str, payload: Payload) -> None:
        """Change the load carried in ``arm``'s hand (kg, m in the gripper frame) while running."""
        self.dynamics.set_payload(arm, payload)

    def step(self, state: RobotState) -> StepResult:
        """Motor commands for the measured ``state`` (already assembled into ``state.q``)."""
        if not self.started:
            raise RuntimeError("WholeBodyController.step before start(): no hold pose yet")
        if self.config.gravity_feedforward:
            torques, report = self.dynamics.group_torques(self.dynamics.gravity(state.q))
        else:
            torques, report = {g: self._zeros[g] for g in MOTOR_GROUPS}, None
        commands = {}
        for group in MOTOR_GROUPS:
            if self.modes[group] == Mode.FREE_DRIVE:
                p_des, kp, kd = state.position(group).copy(), self._zeros[group], self.free_drive_kd[group]
            else:
                p_des, kp, kd = self.hold_pose[group], self.kp[group], self.kd[group]
            commands[group] = MotorCommand(p_des, self._zeros[group], kp, kd, torques[group],
                                           mode=self.config.motor_mode)
        return StepResult(commands, report.clamped if report is not None else {})
