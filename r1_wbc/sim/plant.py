"""The simulated R1: a MuJoCo model of ``urdf/r1.urdf`` that behaves like the robot behind its driver.

Each torso and arm motor applies the driver's hybrid law to its latest command,

    τ = clip(kp·(p_des − q) + kd·(v_des − q̇) + t_ff, −τ_max, τ_max)        (Nm)

with τ_max the URDF effort, on top of passive joint damping, Coulomb friction and rotor inertia (armature) from
``configs/sim.yaml``. Until a group's first command, it rests as on its stand (joint equality constraints at the
start pose); after that only commands drive it, so zero torque lets an arm fall.

The grippers follow their stroke set point (0–100 mm, both fingers each at half the stroke) at a limited speed.
The chassis is :class:`r1_wbc.sim.base.SwerveBase`: the modules steer toward ``p_des`` at the steering rate within
±90° and their wheel speeds follow ``v_des`` with a first-order lag; the base moves kinematically by the
least-squares rigid twist of the module velocities. The MuJoCo world is ``base_link``: the arm dynamics feel the
base's acceleration as the inertial force of a translating frame, gravity taken as ``g − a_base`` with ``a_base =
v̇ + ω × v`` the acceleration of the ``base_link`` origin in ``base_link``, and ``g = R_wbᵀ·(0, 0, −9.81)`` with
``R_wb = R_floor·R_z(yaw)`` the base's orientation on a floor tilted by ``floor_tilt`` (roll, pitch; the base's planar
pose is on the floor's plane). The centrifugal and Euler forces of the
base's turning are left out (they would reach ω²·r = 4.5 m/s² at 3 rad/s, 0.5 m from the origin). Contacts are
off: the plant has no floor or self-collision. Commands and readings are the simulator's own values
(:mod:`r1_wbc.sim.driver_values`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS, RobotModel
from r1_wbc.sim.base import BasePose, SwerveBase, module_positions
from r1_wbc.sim.config import SimConfig
from r1_wbc.sim.driver_values import JointReadings, ModuleReadings, ModuleTargets, MotorTarget

GRIPPERS = ("left_gripper", "right_gripper")


def _rotation_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rotation_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class ExternalWrench:
    """A force (N) and torque (Nm), world frame, at a body's centre of mass until ``until`` (sim time, s)."""

    body: int
    force: np.ndarray
    torque: np.ndarray
    until: float


class R1Plant:
    """MuJoCo plant of the R1. Advance it with :meth:`step`; read it with the ``*_feedback`` methods."""

    def __init__(self, robot: RobotModel, config: SimConfig) -> None:
        self.robot = robot
        self.config = config
        spec = mujoco.MjSpec.from_file(str(robot.urdf_path))
        spec.compiler.fusestatic = False  # keep gripper links and other fixed children as bodies of their own
        spec.option.timestep = config.physics_step
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        for group in MOTOR_GROUPS:
            physics = config.physics(group)
            for i, name in enumerate(GROUP_JOINTS[group]):
                joint = spec.joint(name)
                joint.damping = [physics.damping[i], 0.0, 0.0]  # MuJoCo 4: polynomial damping coefficients
                joint.frictionloss = physics.friction[i]
                joint.armature = physics.armature[i]
                # The stand: holds the joint at its start pose until the group's first command.
                stand = spec.add_equality(name=f"stand_{name}", type=mujoco.mjtEq.mjEQ_JOINT, name1=name)
                stand.solref = [2.0 * config.physics_step, 1.0]
                stand.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]
        for gripper in GRIPPERS:
            # The fingers' gearing is not backdrivable: they hold their stroke set point rigidly, so the arm
            # carries their full weight (as the rigid-body model assumes).
            for name in GROUP_JOINTS[gripper]:
                finger = spec.add_equality(name=f"servo_{name}", type=mujoco.mjtEq.mjEQ_JOINT, name1=name)
                finger.solref = [2.0 * config.physics_step, 1.0]
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)

        def dofs(group: str) -> np.ndarray:
            return np.array([self.model.jnt_dofadr[self.model.joint(j).id] for j in GROUP_JOINTS[group]])

        def qadr(group: str) -> np.ndarray:
            return np.array([self.model.jnt_qposadr[self.model.joint(j).id] for j in GROUP_JOINTS[group]])

        self.dof = {group: dofs(group) for group in GROUP_JOINTS}
        self.qpos_adr = {group: qadr(group) for group in GROUP_JOINTS}
        self.finger_servo_ids = {g: np.array([self.model.equality(f"servo_{j}").id for j in GROUP_JOINTS[g]])
                                 for g in GRIPPERS}
        self.stand_ids = {group: np.array([self.model.equality(f"stand_{j}").id for j in GROUP_JOINTS[group]])
                          for group in MOTOR_GROUPS}
        # The motor law runs over every motor at once: the groups' entries side by side, in MOTOR_GROUPS order.
        sizes = [len(GROUP_JOINTS[group]) for group in MOTOR_GROUPS]
        starts = np.cumsum([0, *sizes])
        self._motors = {group: slice(int(starts[i]), int(starts[i + 1])) for i, group in enumerate(MOTOR_GROUPS)}
        self._motor_dof = np.concatenate([self.dof[group] for group in MOTOR_GROUPS])
        self._motor_qadr = np.concatenate([self.qpos_adr[group] for group in MOTOR_GROUPS])
        self._effort = np.concatenate([robot.limits(group).effort for group in MOTOR_GROUPS])
        self._neg_effort = -self._effort
        # kp, kd, p_des, v_des, t_ff per motor; zero for a group on its stand, so that its law gives zero torque
        self._law = np.zeros((5, int(starts[-1])))
        self._torque = np.zeros(int(starts[-1]))  # Nm, the law's output of the latest step
        self._wrenched = False  # xfrc_applied holds a wrench of the latest step
        self._felt_rest = False  # gravity last set for a base at rest (see _feel_base_acceleration)
        # The kinematic joints' addresses, and the fingers' servo set points, as index arrays for one write each
        self._chassis_qadr = np.concatenate([self.qpos_adr["steering"], self.qpos_adr["wheels"]])
        self._chassis_dof = np.concatenate([self.dof["steering"], self.dof["wheels"]])
        self._zero_steering_rate = np.zeros(len(self.dof["steering"]))
        self._finger_servos = np.concatenate([self.finger_servo_ids[g] for g in GRIPPERS])
        self._finger_count = [len(self.finger_servo_ids[g]) for g in GRIPPERS]
        self._strokes_set: list[float] = []  # the strokes (mm) the fingers' servos were last moved to
        self._dt = config.physics_step  # s, cached: reading model.opt costs a microsecond

        self.commands: dict[str, MotorTarget | None] = {group: None for group in MOTOR_GROUPS}
        self.stroke_mm = {g: config.initial_stroke_mm for g in GRIPPERS}
        self.stroke_target_mm = dict(self.stroke_mm)
        self.chassis = SwerveBase(module_positions(robot), config.chassis)
        self.base: BasePose = self.chassis.pose
        self.base_acceleration = np.zeros(3)  # m/s², of the base_link origin in base_link
        self._twist_before = self.base.twist.copy()
        self._gravity = self.model.opt.gravity.copy()  # the world's, m/s²
        roll, pitch = config.floor_tilt
        self.floor_rotation = _rotation_x(roll) @ _rotation_y(pitch)
        self.wrenches: list[ExternalWrench] = []
        self.energy_used_wh = 0.0
        self.power_w = config.battery.idle_power_w

        for group, pose in config.initial_pose.items():
            self.data.qpos[self.qpos_adr[group]] = pose
        for gripper in GRIPPERS:
            self.data.qpos[self.qpos_adr[gripper]] = self.stroke_mm[gripper] / 2000.0
        for group in MOTOR_GROUPS:
            self.model.eq_data[self.stand_ids[group], 0] = self.data.qpos[self.qpos_adr[group]]
            self.data.eq_active[self.stand_ids[group]] = 1
        self._write_kinematic_joints()
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulated time since start (s)."""
        return float(self.data.time)

    # --- inputs -----------------------------------------------------------------------------------------

    def set_motor_command(self, group: str, command: MotorTarget) -> None:
        """Latest hybrid command of a motor group (driver order); the first one lifts the group off its stand."""
        if len(command.p_des) != len(GROUP_JOINTS[group]):
            raise ValueError(f"{group}: command for {len(command.p_des)} joints, group has {len(GROUP_JOINTS[group])}")
        self.commands[group] = command
        self._law[:, self._motors[group]] = (command.kp, command.kd, command.p_des, command.v_des, command.t_ff)
        self.data.eq_active[self.stand_ids[group]] = 0

    def on_stand(self, group: str) -> bool:
        return self.commands[group] is None

    def set_stroke_target(self, gripper: str, stroke_mm: float) -> None:
        """Gripper set point (mm), clipped to 0–100 mm; the fingers move there at the configured speed."""
        self.stroke_target_mm[gripper] = float(np.clip(stroke_mm, 0.0, 100.0))

    def set_chassis_command(self, targets: ModuleTargets) -> None:
        """Module set points: steering angles (rad, clipped to the limit) and wheel speeds (m/s)."""
        self.chassis.set_targets(targets)

    def apply_wrench(self, link: str, force: np.ndarray, torque: np.ndarray, duration: float) -> None:
        """Push ``link`` with ``force`` (N) and ``torque`` (Nm), world frame, at its centre of mass, for
        ``duration`` seconds of simulated time."""
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, link)
        if body < 0:
            raise ValueError(f"unknown link {link!r}")
        if not (np.all(np.isfinite(force)) and np.all(np.isfinite(torque)) and np.isfinite(duration)
                and duration >= 0.0):
            raise ValueError("wrench and duration must be finite, duration >= 0")
        self.wrenches.append(ExternalWrench(body, np.asarray(force, float), np.asarray(torque, float),
                                            self.time + duration))

    # --- physics ----------------------------------------------------------------------------------------

    def step(self, count: int = 1) -> None:
        """Advance ``count`` physics steps."""
        for _ in range(count):
            self._apply_motor_law()
            self._apply_wrenches()
            mujoco.mj_step(self.model, self.data)
            self._step_grippers_and_chassis()
            self._write_kinematic_joints()
            self._feel_base_acceleration()

    def _apply_motor_law(self) -> None:
        """The hybrid law of every commanded motor, clipped to its effort; zero torque for a group on its stand."""
        data = self.data
        q = data.qpos[self._motor_qadr]
        qd = data.qvel[self._motor_dof]
        kp, kd, p_des, v_des, t_ff = self._law
        tau = kp * (p_des - q) + kd * (v_des - qd) + t_ff
        np.minimum(tau, self._effort, out=tau)
        np.maximum(tau, self._neg_effort, out=tau)
        data.qfrc_applied[self._motor_dof] = tau
        self._torque = tau
        self.power_w = self.config.battery.idle_power_w + float(np.abs(tau) @ np.abs(qd))
        self.energy_used_wh += self.power_w * self._dt / 3600.0

    def _apply_wrenches(self) -> None:
        if not (self.wrenches or self._wrenched):
            return
        self.data.xfrc_applied[:] = 0.0
        self.wrenches = [w for w in self.wrenches if w.until > self.time]
        for wrench in self.wrenches:
            self.data.xfrc_applied[wrench.body, :3] += wrench.force
            self.data.xfrc_applied[wrench.body, 3:] += wrench.torque
        self._wrenched = bool(self.wrenches)

    def _step_grippers_and_chassis(self) -> None:
        dt = self._dt
        step_mm = self.config.gripper_speed_mm_s * dt
        for gripper in GRIPPERS:
            error = self.stroke_target_mm[gripper] - self.stroke_mm[gripper]
            self.stroke_mm[gripper] += min(max(error, -step_mm), step_mm)
        self.chassis.step(dt)

    def _feel_base_acceleration(self) -> None:
        """The gravity of the next physics step: ``g − a_base``, ``a_base = v̇ + ω × v`` from this step's change of
        the base twist ``(v_x, v_y, ω)`` (m/s², base_link). A base at rest keeps the gravity last set for it."""
        if self._felt_rest and self.chassis.resting:
            return
        vx, vy, omega = self.base.twist
        rate = (self.base.twist - self._twist_before) / self._dt
        self.base_acceleration = np.array([rate[0] - omega * vy, rate[1] + omega * vx, 0.0])
        self._twist_before = self.base.twist.copy()
        self.model.opt.gravity[:] = self.base_orientation().T @ self._gravity - self.base_acceleration
        self._felt_rest = self.chassis.resting and not self.base_acceleration.any()

    def base_orientation(self) -> np.ndarray:
        """``R_wb``: the rotation of ``base_link`` in the world, ``R_floor·R_z(yaw)``."""
        return self.floor_rotation @ _rotation_z(self.base.yaw)

    def _write_kinematic_joints(self) -> None:
        """Steering and wheel joints (on the fixed base, coupled to nothing else) are set kinematically; the
        fingers' servo constraints move to the current stroke."""
        chassis = self.chassis
        data = self.data
        data.qpos[self._chassis_qadr] = np.concatenate([chassis.steering, chassis.wheel_angle])
        data.qvel[self._chassis_dof] = np.concatenate([self._zero_steering_rate,
                                                        chassis.wheel_speed / self.config.chassis.wheel_radius])
        strokes = [self.stroke_mm[g] for g in GRIPPERS]
        if strokes != self._strokes_set:
            self.model.eq_data[self._finger_servos, 0] = np.repeat(strokes, self._finger_count) / 2000.0
            self._strokes_set = strokes

    # --- outputs ----------------------------------------------------------------------------------------

    def joint_feedback(self, group: str, stamp: float) -> JointReadings:
        """Measured positions (rad), velocities (rad/s) and applied torques (Nm) of a motor group, at ``stamp``."""
        # On its stand a group feels the stand's constraint torque; commanded, its motors' law.
        torque = self.data.qfrc_constraint[self.dof[group]] if self.commands[group] is None else \
            self._torque[self._motors[group]]
        return JointReadings(self.data.qpos[self.qpos_adr[group]].copy(), self.data.qvel[self.dof[group]].copy(),
                             torque.copy(), stamp)

    def chassis_feedback(self, stamp: float) -> ModuleReadings:
        """Measured steering angles (rad) and wheel speeds (m/s) of the modules, at ``stamp``."""
        return self.chassis.readings(stamp)

    def body_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (m) and rotation matrix of ``link`` in ``base_link`` (the MuJoCo world is the base)."""
        body = self.model.body(link).id
        return self.data.xpos[body].copy(), self.data.xmat[body].reshape(3, 3).copy()

    def state_of_charge(self) -> float:
        """Battery charge (%), falling with the energy drawn since start."""
        battery = self.config.battery
        return max(0.0, battery.initial_charge - 100.0 * self.energy_used_wh / battery.capacity_wh)

    def set_state_of_charge(self, charge: float) -> None:
        """Set the battery's charge (%, 0..100; test API); it drains on from there."""
        if not (math.isfinite(charge) and 0.0 <= charge <= 100.0):
            raise ValueError(f"state of charge {charge} % outside 0..100 %")
        battery = self.config.battery
        self.energy_used_wh = (battery.initial_charge - charge) * battery.capacity_wh / 100.0

    def battery_voltage(self) -> float:
        """Open-circuit voltage, linear in the state of charge, less the drop over the internal resistance."""
        battery = self.config.battery
        soc = self.state_of_charge() / 100.0
        return battery.empty_voltage + soc * (battery.full_voltage - battery.empty_voltage) - \
            battery.internal_resistance * self.battery_current()

    def battery_current(self) -> float:
        """Current drawn (A): the electrical power of idle load and motors over the full-charge voltage."""
        return self.power_w / self.config.battery.full_voltage

    def bias_torques(self, qpos: np.ndarray) -> np.ndarray:
        """MuJoCo's own bias forces (gravity at zero velocity) at MuJoCo configuration ``qpos`` (Nm), computed on
        a scratch copy of the data: an independent reference for the controller's gravity model."""
        scratch = mujoco.MjData(self.model)
        scratch.qpos[:] = qpos
        mujoco.mj_forward(self.model, scratch)
        return scratch.qfrc_bias.copy()
