"""WholeBodyController: the modes and the per-tick step from measured state to motor commands.

Every motor group (torso, left arm, right arm) has a commanded state ``(q_c, v_c, a_c)`` and a mode:

- **hold**: ``q_c`` fixed (the pose measured on entering hold, or where the last motion ended);
- **free-drive** (arms): ``q_c`` = the measured pose, ``kp`` = 0, light damping, so the arm floats under a hand;
- **joint move**: ``q_c`` follows a synchronised, jerk-limited Ruckig trajectory to a joint target;
- **ik**: ``q_c`` follows the whole-body IK, which tracks the jerk-limited smoothing of each hand target. A hand
  target brings every group that is not in free-drive or a joint move under the IK, so the torso joins in and the
  other hand keeps its pose; once every hand has settled, those groups return to hold where they are.

Motor commands: ``p_des = q_c``, ``v_des = v_c``, configured gains (free-drive: ``kp`` = 0), and
``t_ff = M(q)·a_c + C(q, v_c)·v_c + g(q)`` at the measured ``q`` (just g(q) at rest), clamped to the torque
limits with every clamp reported. Transitions start from the current commanded state, so ``p_des``, ``v_des`` and
``t_ff`` stay continuous; hold entered from free-drive captures the measured pose, which free-drive was sending.

Safe states (driven by :class:`r1_wbc.safety.supervisor.Supervisor`): :meth:`freeze` pauses a group at its commanded ``p_des``
(``v_des`` = 0) and :meth:`unfreeze` resumes its motion, re-planned from rest there; :meth:`safe_hold` stops a group
where it is commanded; :meth:`brake` ends its motion along a jerk-limited stop; :meth:`rehold` moves ``p_des`` from
where it is held to the measured pose (after a damped hold); :attr:`locked` refuses new targets with a reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import pinocchio as pin
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from r1_wbc.control.commands import CommandError, JointTarget, PoseTarget
from r1_wbc.robot.config import R1Config
from r1_wbc.control.dynamics import Payload, RigidBodyDynamics
from r1_wbc.control.ik import IKStatus, WholeBodyIK
from r1_wbc.robot.model import ARMS, GROUP_JOINTS, MOTOR_GROUPS, RobotModel
from r1_wbc.control.state import MotorCommand, RobotState
from r1_wbc.control.trajectory import JointMotion, PoseSmoother, TrajectoryError

# IK groups return to hold once every smoothed target has arrived and each hand has stayed this close to its
# target for SETTLED_TICKS ticks (what remains is slow posture drift in the null space, not worth the motion).
SETTLED_POSITION = 5e-4   # m
SETTLED_ORIENTATION = 2e-3  # rad
SETTLED_TICKS = 50


def stopping_point(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                   max_acceleration: np.ndarray, max_jerk: np.ndarray) -> np.ndarray:
    """Where the time-optimal jerk-limited stop from ``(position, velocity, acceleration)`` comes to rest, per DoF.

    The stop is Ruckig's velocity interface to a target velocity of 0 under ``max_acceleration`` and ``max_jerk``
    (units of the DoF: m or rad, per s, s², s³); the returned position is the end of that trajectory."""
    dofs = len(position)
    inp = InputParameter(dofs)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = np.asarray(position, dtype=float).tolist()
    inp.current_velocity = np.asarray(velocity, dtype=float).tolist()
    inp.current_acceleration = np.asarray(acceleration, dtype=float).tolist()
    inp.target_velocity = [0.0] * dofs
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = [1e3] * dofs  # unused by the velocity interface, but must be valid
    inp.max_acceleration = np.asarray(max_acceleration, dtype=float).tolist()
    inp.max_jerk = np.asarray(max_jerk, dtype=float).tolist()
    trajectory = Trajectory(dofs)
    if Ruckig(dofs).calculate(inp, trajectory) not in (Result.Working, Result.Finished):
        return np.asarray(position, dtype=float).copy()  # no valid stop: stay where it is
    end, _velocity, _acceleration = trajectory.at_time(trajectory.duration)
    return np.array(end, dtype=float)


class Mode(str, Enum):
    HOLD = "hold"
    FREE_DRIVE = "free_drive"
    JOINT_MOVE = "joint_move"
    IK = "ik"


@dataclass
class StepResult:
    """Motor commands per group (driver order) and the feedforward clamps of this tick (joint → (asked, sent))."""

    commands: dict[str, MotorCommand]
    strokes_mm: dict[str, float]
    clamped: dict[str, tuple[float, float]] = field(default_factory=dict)


class WholeBodyController:
    """Modes and motor commands for torso and arms; one :meth:`step` per control tick of ``1/control_rate_hz``."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        self.robot = robot
        self.config = config
        self.dt = 1.0 / config.control_rate_hz
        self.dynamics = RigidBodyDynamics(robot, {g: config.group(g).array("torque") for g in MOTOR_GROUPS},
                                          {g: config.group(g).array("rotor_inertia") for g in MOTOR_GROUPS
                                           if config.group(g).rotor_inertia})
        for arm, payload in config.payloads.items():
            self.dynamics.set_payload(arm, Payload(payload.mass, tuple(payload.com)))
        self.ik = WholeBodyIK(robot, config, self.dt)
        cartesian = config.cartesian
        self.smoothers = {arm: PoseSmoother(self.dt, (cartesian.linear_velocity, cartesian.linear_acceleration,
                                                      cartesian.linear_jerk),
                                            (cartesian.angular_velocity, cartesian.angular_acceleration,
                                             cartesian.angular_jerk)) for arm in ARMS}
        self.hand_targets: dict[str, PoseTarget | None] = {arm: None for arm in ARMS}
        self.motions = {g: JointMotion(robot.group_size(g), self.dt, config.group(g).array("velocity"),
                                       config.group(g).array("acceleration"), config.group(g).array("jerk"),
                                       config.group(g).array("position_lower"), config.group(g).array("position_upper"))
                        for g in MOTOR_GROUPS}
        self.modes: dict[str, Mode] = {group: Mode.HOLD for group in MOTOR_GROUPS}
        self.q_c = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self.v_c = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self.a_c = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self.kp = {g: config.group(g).array("kp") for g in MOTOR_GROUPS}
        self.kd = {g: config.group(g).array("kd") for g in MOTOR_GROUPS}
        self.accel_limit = {g: config.group(g).array("acceleration") for g in MOTOR_GROUPS}
        self.free_drive_kd = {arm: config.group(arm).array("free_drive_kd") if config.group(arm).free_drive_kd
                              else np.zeros(robot.group_size(arm)) for arm in ARMS}
        self._zeros = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self._v_full = np.zeros(robot.nv)
        self._q_plan = robot.neutral()
        self.torque_limited: list[str] = []
        self.static_share = {g: (config.ik.torso_static_torque_share if g == "torso"
                                 else config.ik.arm_static_torque_share) for g in MOTOR_GROUPS}
        self._a_full = np.zeros(robot.nv)
        self._settled_ticks = 0
        self.ik_error = ""
        self.stroke_mm: dict[str, float] = {}
        self.stroke_target_mm: dict[str, float] = {}
        # Groups (motor groups and grippers) refusing new targets, with the reason (set by the safety supervisor).
        self.locked: dict[str, str] = {}
        self.frozen: set[str] = set()
        self.started = False

    # --- modes ------------------------------------------------------------------------------------------

    def start(self, state: RobotState) -> None:
        """Enter hold for every group at the measured pose (the first command must not move the robot)."""
        for group in MOTOR_GROUPS:
            self._hold(group, state.position(group))
        self.stroke_mm = dict(state.stroke_mm)
        self.stroke_target_mm = dict(state.stroke_mm)
        self.started = True

    def _hold(self, group: str, pose: np.ndarray) -> None:
        self.q_c[group] = pose.copy()
        self.v_c[group][:] = 0.0
        self.a_c[group][:] = 0.0
        self.modes[group] = Mode.HOLD

    def _check_unlocked(self, group: str, what: str) -> None:
        if group in self.locked:
            raise CommandError(f"{what} refused: {self.locked[group]}")

    def freeze(self, group: str) -> None:
        """Pause ``group`` at its commanded ``p_des``, ``v_des`` = 0; its mode and target stay for :meth:`unfreeze`."""
        self.frozen.add(group)
        self.v_c[group][:] = 0.0
        self.a_c[group][:] = 0.0

    def unfreeze(self, group: str) -> None:
        """Resume a frozen ``group``: a joint move is re-planned from rest at ``p_des`` to its target, a hand's
        smoothed target restarts from rest at the hand's commanded pose (``p_des`` and ``v_des`` continuous)."""
        if group not in self.frozen:
            return
        self.frozen.discard(group)
        if self.modes[group] == Mode.JOINT_MOVE:
            self._replan(group, np.array(self.motions[group].inp.target_position))
        elif self.modes[group] == Mode.IK:
            self.ik.set_external(group, None)
            if group in ARMS and self.hand_targets[group] is not None:
                self.smoothers[group].reset(self.ik.hand_pose(group))
                self._retarget(group, self.hand_targets[group].pose)

    def _replan(self, group: str, target: np.ndarray) -> None:
        """Joint move of ``group`` from its commanded state to ``target``; if Ruckig cannot plan it, hold."""
        try:
            self.motions[group].start(self.q_c[group], self.v_c[group], self.a_c[group], target)
            self.modes[group] = Mode.JOINT_MOVE
        except TrajectoryError:
            self.safe_hold(group)

    def _retarget(self, arm: str, pose: np.ndarray) -> None:
        """New smoothed target for ``arm``'s hand; if Ruckig cannot plan it, hold the arm."""
        try:
            self.smoothers[arm].set_target(pose)
        except TrajectoryError:
            self.safe_hold(arm)

    def safe_hold(self, group: str) -> None:
        """Stop ``group`` where it is commanded: its motion, hand target or free-drive ends, ``p_des`` stays."""
        self.frozen.discard(group)
        if group in ARMS:
            self.hand_targets[group] = None
        self._hold(group, self.q_c[group])

    def hold_measured(self, group: str, state: RobotState) -> None:
        """Hold ``group`` at its measured pose (clipped into the joint limits), as at start."""
        limits = self.config.group(group)
        self._hold(group, np.clip(state.position(group), limits.position_lower, limits.position_upper))

    def rehold(self, group: str, state: RobotState) -> None:
        """Move the held ``p_des`` to the measured pose along a jerk-limited move (after a damped hold, where the
        group may have sagged): nothing pulls the arm back, and ``p_des`` stays continuous."""
        limits = self.config.group(group)
        target = np.clip(state.position(group), limits.position_lower, limits.position_upper)
        self.safe_hold(group)
        self._replan(group, target)

    def brake(self, group: str) -> None:
        """End ``group``'s motion along the time-optimal jerk-limited stop from its commanded state.

        A joint move is re-planned to the point where the stop comes to rest (clipped into the joint limits); a
        hand under the IK gets, as its new target, the pose where its smoothed target comes to rest."""
        if self.modes[group] == Mode.JOINT_MOVE:
            limits = self.config.group(group)
            stop = stopping_point(self.q_c[group], self.v_c[group], self.a_c[group], self.accel_limit[group],
                                  np.asarray(self.motions[group].inp.max_jerk))
            self._replan(group, np.clip(stop, limits.position_lower, limits.position_upper))
        elif group in ARMS and self.modes[group] == Mode.IK and self.hand_targets[group] is not None:
            smoother = self.smoothers[group]
            inp = smoother.motion.inp
            stop = stopping_point(smoother.state, smoother.velocity, smoother.acceleration,
                                  np.asarray(inp.max_acceleration), np.asarray(inp.max_jerk))
            pose = np.eye(4)
            pose[:3, :3] = smoother.reference @ pin.exp3(stop[3:])
            pose[:3, 3] = stop[:3]
            self.hand_targets[group] = PoseTarget(group, pose, self.hand_targets[group].position_only)
            self._retarget(group, pose)

    def hold_stroke(self, gripper: str) -> None:
        """Stop ``gripper`` at its current commanded stroke."""
        self.stroke_target_mm[gripper] = self.stroke_mm[gripper]

    def set_free_drive(self, arm: str, enabled: bool, state: RobotState) -> str:
        """Free-drive ``arm`` (True) or hold it where it is (False); returns a sentence for the log."""
        if arm not in ARMS:
            raise CommandError(f"unknown arm {arm!r}; arms: {', '.join(ARMS)}")
        self._check_unlocked(arm, f"{arm} free-drive")
        previous = self.modes[arm]
        self.hand_targets[arm] = None
        if enabled:
            self.modes[arm] = Mode.FREE_DRIVE
        else:
            self._hold(arm, state.position(arm))
        return f"{arm}: {previous.value} -> {self.modes[arm].value}"

    def set_stroke_target(self, gripper: str, stroke_mm: float) -> None:
        """Open or close ``gripper`` to ``stroke_mm`` (clipped to the configured range) at the configured rate."""
        if gripper not in self.stroke_target_mm:
            raise CommandError(f"unknown gripper {gripper!r}; grippers: {', '.join(self.stroke_target_mm)}")
        self._check_unlocked(gripper, f"{gripper} stroke")
        limits = self.config.gripper
        self.stroke_target_mm[gripper] = float(np.clip(stroke_mm, limits.stroke_min_mm, limits.stroke_max_mm))

    def set_payload(self, arm: str, payload: Payload) -> None:
        """Change the load carried in ``arm``'s hand (kg, m in the gripper frame) while running."""
        self.dynamics.set_payload(arm, payload)

    def set_joint_target(self, target: JointTarget) -> float:
        """Move a group to a joint target along a jerk-limited trajectory; returns its duration (s)."""
        group = target.group
        self._check_unlocked(group, f"{group} joint target")
        if self.modes[group] == Mode.FREE_DRIVE:
            raise CommandError(f"{group} is in free-drive: leave it before sending joint targets")
        if group in ARMS:
            self.hand_targets[group] = None
        try:
            duration = self.motions[group].start(self.q_c[group], self.v_c[group], self.a_c[group],
                                                 target.positions, target.velocity_cap)
        except TrajectoryError as exc:
            self.safe_hold(group)
            raise CommandError(f"{group} joint target: {exc}; holding") from None
        self.modes[group] = Mode.JOINT_MOVE
        return duration

    def set_hand_target(self, target: PoseTarget) -> None:
        """Approach a hand pose (base_link) along a jerk-limited path, solved by the whole-body IK each tick."""
        arm = target.arm
        self._check_unlocked(arm, f"{arm} pose target")
        if self.modes[arm] == Mode.FREE_DRIVE:
            raise CommandError(f"{arm} is in free-drive: leave it before sending pose targets")
        if not any(mode == Mode.IK for mode in self.modes.values()):
            self.ik.reset(self.q_c)
        for group in MOTOR_GROUPS:
            if self.modes[group] != Mode.IK and group not in self.locked and (self.modes[group] == Mode.HOLD
                                                                              or group == arm):
                self.modes[group] = Mode.IK
                self.ik.set_external(group, None)
                if group in ARMS:  # a hand joining the IK starts smoothing from where it is
                    self.smoothers[group].reset(self.ik.hand_pose(group))
        self.hand_targets[arm] = target
        try:
            self.smoothers[arm].set_target(target.pose)
        except TrajectoryError as exc:
            self.safe_hold(arm)
            raise CommandError(f"{arm} pose target: {exc}; holding") from None
        self._settled_ticks = 0

    # --- the tick ---------------------------------------------------------------------------------------

    def step(self, state: RobotState) -> StepResult:
        """Motor commands for the measured ``state`` (already assembled into ``state.q``)."""
        if not self.started:
            raise RuntimeError("WholeBodyController.step before start(): no hold pose yet")
        for group in MOTOR_GROUPS:
            mode = self.modes[group]
            if group in self.frozen:
                continue
            if mode == Mode.FREE_DRIVE:
                self.q_c[group] = state.position(group).copy()
                self.v_c[group][:] = 0.0
                self.a_c[group][:] = 0.0
            elif mode == Mode.JOINT_MOVE:
                sample = self.motions[group].step()
                self.q_c[group], self.v_c[group], self.a_c[group] = sample.position, sample.velocity, \
                    sample.acceleration
                if sample.finished:
                    self._hold(group, sample.position)
        if any(mode == Mode.IK for mode in self.modes.values()):
            self._step_ik()
        step_mm = self.config.gripper.stroke_rate_mm_s * self.dt
        for gripper, target in self.stroke_target_mm.items():
            self.stroke_mm[gripper] += float(np.clip(target - self.stroke_mm[gripper], -step_mm, step_mm))
        return self._motor_commands(state)

    def _step_ik(self) -> None:
        for group in MOTOR_GROUPS:
            if self.modes[group] != Mode.IK or group in self.frozen:
                self.ik.set_external(group, self.q_c[group])
        hands_done = True
        for arm in ARMS:
            target = self.hand_targets[arm]
            if target is None or self.modes[arm] != Mode.IK or arm in self.frozen:
                continue
            hands_done &= self.smoothers[arm].step()
            self.ik.set_hand_target(arm, self.smoothers[arm].pose(), target.position_only)
        try:
            solved = self.ik.step()
            overloaded = self._overloaded(solved)
            if overloaded and self.modes["torso"] == Mode.IK:
                self.ik.set_external("torso", self.q_c["torso"])
                solved = self.ik.step()
                self.ik.set_external("torso", None)
                overloaded = self._overloaded(solved)
            if overloaded:  # even without the torso: keep the last commanded state
                self.ik.set_positions(self.q_c)
                self.torque_limited = overloaded
                solved = {group: self.q_c[group].copy() for group in MOTOR_GROUPS}
            else:
                self.torque_limited = []
        except RuntimeError as exc:  # an infeasible QP: stop where the commanded state is
            self.ik_error = f"IK failed, holding: {exc}"
            for group in MOTOR_GROUPS:
                if self.modes[group] == Mode.IK:
                    self._hold(group, self.q_c[group])
            for arm in ARMS:
                self.hand_targets[arm] = None
            return
        for group in MOTOR_GROUPS:
            if self.modes[group] != Mode.IK or group in self.frozen:
                continue
            velocity = (solved[group] - self.q_c[group]) / self.dt
            acceleration = np.clip((velocity - self.v_c[group]) / self.dt, -self.accel_limit[group],
                                   self.accel_limit[group])
            self.q_c[group], self.v_c[group], self.a_c[group] = solved[group], velocity, acceleration
        for arm in ARMS:
            if self.modes[arm] == Mode.IK and arm not in self.frozen:
                position_error, orientation_error = self.ik.hand_error(arm)
                hands_done &= position_error < SETTLED_POSITION and orientation_error < SETTLED_ORIENTATION
        self._settled_ticks = self._settled_ticks + 1 if hands_done else 0
        if self._settled_ticks >= SETTLED_TICKS:
            for group in MOTOR_GROUPS:
                if self.modes[group] == Mode.IK:
                    self._hold(group, self.q_c[group])

    def _overloaded(self, positions: dict[str, np.ndarray]) -> list[str]:
        """Joints whose static gravity load at ``positions`` exceeds the configured share of their torque limit.

        The IK knows no torques: a step into such a pose is refused (the torso is frozen for that tick and the
        arms go on alone), so that the robot never bends into a pose its motors cannot hold with a margin left
        for the motion itself."""
        for group, values in positions.items():
            self.robot.set_group(self._q_plan, group, values)
        gravity = self.dynamics.gravity(self._q_plan)
        names = []
        for group in MOTOR_GROUPS:
            load = np.abs(gravity[self.robot.v_index[group]])
            for i in np.flatnonzero(load > self.static_share[group] * self.dynamics.torque_limits[group]):
                names.append(GROUP_JOINTS[group][i])
        return names

    def _motor_commands(self, state: RobotState) -> StepResult:
        for group in MOTOR_GROUPS:
            index = self.robot.v_index[group]
            self._v_full[index] = self.v_c[group]
            self._a_full[index] = self.a_c[group]
        if self.config.gravity_feedforward:
            tau = self.dynamics.inverse_dynamics(state.q, self._v_full, self._a_full)
            torques, clamped = self.dynamics.group_torques(tau)
        else:
            torques, clamped = self._zeros, {}
        commands = {}
        for group in MOTOR_GROUPS:
            free = self.modes[group] == Mode.FREE_DRIVE
            commands[group] = MotorCommand(self.q_c[group].copy(), self.v_c[group].copy(),
                                           self._zeros[group] if free else self.kp[group],
                                           self.free_drive_kd[group] if free else self.kd[group],
                                           torques[group], mode=self.config.motor_mode)
        return StepResult(commands, dict(self.stroke_mm), clamped)

    # --- reporting --------------------------------------------------------------------------------------

    def ik_status(self) -> IKStatus:
        return self.ik.status(self.torque_limited)
