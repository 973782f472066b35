"""Typed configuration of the stack (``configs/r1.yaml``) and its loader.

Every figure has a unit in its name or its docstring. Loading validates the file twice: against the schema
(types, ranges, lengths) and against the robot model (operational limits inside the URDF's). Any failure raises
:class:`ConfigError` with a message naming the file, the key and the allowed range.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS, REPO_ROOT, RobotModel

DEFAULT_CONFIG = REPO_ROOT / "configs" / "r1.yaml"
# Safety timing for a simulated R1 on the controller's own computer, merged over a config (``r1-wbc demo``).
SIM_HOST_CONFIG = REPO_ROOT / "configs" / "sim_host.yaml"


SchemaT = TypeVar("SchemaT", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration file is unreadable or holds a value outside its allowed range."""


def bounded(gt: float | None = None, ge: float | None = None, le: float | None = None) -> Any:
    """A finite float type within the given bounds (a load error names them)."""
    return Annotated[float, Field(gt=gt, ge=ge, le=le, allow_inf_nan=False)]


PositiveFloat = bounded(gt=0.0)
NonNegativeFloat = bounded(ge=0.0)
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class JointGroupConfig(StrictModel):
    """Operational limits and motor gains of one motor group, per joint in driver order.

    Positions in rad, velocities in rad/s, accelerations in rad/s², jerks in rad/s³, torques in Nm,
    ``kp`` in Nm/rad, ``kd`` in Nm·s/rad.
    """

    position_lower: list[FiniteFloat]
    position_upper: list[FiniteFloat]
    velocity: list[PositiveFloat]
    acceleration: list[PositiveFloat]
    jerk: list[PositiveFloat]
    torque: list[PositiveFloat]
    kp: list[NonNegativeFloat]
    kd: list[NonNegativeFloat]
    free_drive_kd: list[NonNegativeFloat] = Field(
        default_factory=list, description="damping in free-drive (Nm·s/rad); arms only")
    rotor_inertia: list[NonNegativeFloat] = Field(
        default_factory=list, description="reflected rotor inertia per joint (kg·m²), in the M(q)·a feedforward")

    @model_validator(mode="after")
    def _lower_below_upper(self) -> JointGroupConfig:
        for i, (lo, hi) in enumerate(zip(self.position_lower, self.position_upper)):
            if lo >= hi:
                raise ValueError(f"position_lower[{i}] = {lo} must be below position_upper[{i}] = {hi}")
        return self

    @model_validator(mode="after")
    def _free_drive_within_kd(self) -> JointGroupConfig:
        """The output guard bounds every kd sent by ``kd``: free-drive's damping must lie within it."""
        for i, (free, kd) in enumerate(zip(self.free_drive_kd, self.kd)):
            if free > kd:
                raise ValueError(f"free_drive_kd[{i}] = {free} must not exceed kd[{i}] = {kd}")
        return self

    def array(self, key: str) -> np.ndarray:
        return np.asarray(getattr(self, key), dtype=float)


class PayloadConfig(StrictModel):
    """A load held in a hand: mass (kg) and centre of mass in the gripper link frame (m)."""

    mass: bounded(ge=0.0, le=5.0) = 0.0
    com: tuple[bounded(ge=-0.5, le=0.5), ...] = (0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _three_coordinates(self) -> PayloadConfig:
        if len(self.com) != 3:
            raise ValueError(f"com must have 3 coordinates (x, y, z in m), got {len(self.com)}")
        return self


class ChassisConfig(StrictModel):
    """Swerve base limits: speeds (m/s, rad/s), accelerations (m/s², rad/s²), jerks (m/s³, rad/s³), steering (rad,
    rad/s), the wheel radius (m) and the tip-over safety factor (dimensionless).

    ``max_linear_speed`` bounds the norm of the linear velocity; ``steering_edge_tolerance``: how far beyond an edge
    of the steering range a module at that edge may be wanted (it drives with the cosine of that error) before it
    turns to the other realisation; ``tip_over_safety_factor``: the centre of mass's acceleration is kept below
    ``g·d/h`` divided by this (``d``: distance of the centre of mass to the nearest edge of the wheel triangle,
    ``h``: its height above the floor; :mod:`r1_wbc.base.stability`); ``torque_share``: the share of each torso and
    arm joint's torque limit that gravity and the base's acceleration may ask for together (the rest is for the
    joints' own motion), which bounds the base's acceleration in the current pose."""

    max_linear_speed: bounded(gt=0.0, le=1.5) = 1.5
    max_angular_speed: bounded(gt=0.0, le=3.0) = 3.0
    acceleration_x: PositiveFloat = 2.5
    acceleration_y: PositiveFloat = 1.0
    acceleration_yaw: PositiveFloat = 1.0
    jerk_linear: PositiveFloat = 10.0
    jerk_angular: PositiveFloat = 10.0
    max_wheel_speed: bounded(gt=0.0, le=3.0) = 2.0
    steering_limit: bounded(gt=0.0, le=1.5708) = 1.5708
    steering_rate: bounded(gt=0.0, le=3.1416) = 3.1416
    steering_edge_tolerance: bounded(ge=0.0, le=0.7854) = 0.35
    wheel_radius: bounded(ge=0.02, le=0.3) = 0.07  # m: wheel contacts; /joint_states wheel angles
    tip_over_safety_factor: bounded(ge=1.0, le=5.0) = 1.5
    torque_share: bounded(gt=0.0, le=1.0) = 0.9
    command_timeout: bounded(gt=0.0, le=10.0) = 0.5
    follows_hands: bool = False  # /r1_wbc/base_follows_hands at start: hand targets in odom may move the base
    hands_linear_speed: bounded(gt=0.0, le=1.5) = 0.5   # m/s per axis: the most a hand target asks of the base
    hands_angular_speed: bounded(gt=0.0, le=3.0) = 0.2  # rad/s


STICK_AXES = ("left_x_axis", "left_y_axis", "right_x_axis", "right_y_axis")  # hdas_msg/ControllerSignal fields


class StickAxis(StrictModel):
    """One twist component driven by one stick axis of ``/controller``: the axis, its sign (flip it when the base
    goes the wrong way: the driver document gives neither the axes' signs nor their ranges) and the speed at full
    deflection (m/s or rad/s)."""

    axis: Literal[STICK_AXES]
    sign: Literal[-1, 1] = 1
    full_scale: bounded(ge=0.0, le=3.0)


class RemoteConfig(StrictModel):
    """The robot's own remote controller (``/controller``; :mod:`r1_wbc.base.remote`).

    ``drive_chassis``: in mode 2 ("remote control (chassis)") the base follows the sticks through the chassis path of
    every twist (limits, ramps, flips, timeout, tip-over margin) and host twists are refused; false: in mode 2 the
    base is not commanded at all (for a driver that drives the chassis from the remote itself). ``input_full_scale``:
    an axis' value at full deflection (the range is undocumented; 1.0 for a normalised stick); a value beyond
    ``input_limit`` × that is refused as a misreading. ``dead_zone``: the share of full deflection around centre that
    drives nothing; ``expo``: the share of the cubic term of the stick curve, ``y = (1 − e)·x + e·x³`` (0: linear). The
    base stops when the sticks fall silent for ``chassis.command_timeout``, as on a twist timeout."""

    drive_chassis: bool = True
    input_full_scale: bounded(gt=0.0, le=10000.0) = 1.0
    input_limit: bounded(ge=1.0, le=10.0) = 1.5
    dead_zone: bounded(ge=0.0, le=0.5) = 0.08
    expo: bounded(ge=0.0, le=1.0) = 0.3
    vx: StickAxis = StickAxis(axis="left_y_axis", sign=1, full_scale=0.4)
    vy: StickAxis = StickAxis(axis="left_x_axis", sign=-1, full_scale=0.3)
    omega: StickAxis = StickAxis(axis="right_x_axis", sign=-1, full_scale=0.6)

    @model_validator(mode="after")
    def _distinct_axes(self) -> "RemoteConfig":
        axes = [self.vx.axis, self.vy.axis, self.omega.axis]
        if len(set(axes)) != len(axes):
            raise ValueError(f"vx.axis, vy.axis and omega.axis must be three different sticks axes, got {axes}")
        return self


class BatteryConfig(StrictModel):
    """Battery-aware behaviour from ``/hdas/bms`` (:mod:`r1_wbc.safety.battery`); charges in %, times in s.

    Below ``warning_charge`` the controller warns (once, then every ``warning_period``); below ``critical_charge``
    it refuses new base motion and new arm and torso targets, brings the moving groups to a jerk-limited stop and
    holds them (gravity kept), until the charge is back above ``warning_charge``. A battery report older than
    ``stale_timeout`` (or none) is reported as stale (missing), never taken for an empty battery."""

    warning_charge: bounded(ge=0.0, le=100.0) = 20.0
    critical_charge: bounded(ge=0.0, le=100.0) = 10.0
    warning_period: bounded(gt=0.0, le=3600.0) = 60.0
    stale_timeout: bounded(gt=0.0, le=600.0) = 5.0

    @model_validator(mode="after")
    def _critical_below_warning(self) -> "BatteryConfig":
        if self.critical_charge >= self.warning_charge:
            raise ValueError(f"critical_charge = {self.critical_charge} % must be below warning_charge = "
                             f"{self.warning_charge} %")
        return self


class GripperConfig(StrictModel):
    """Gripper stroke commands: stroke range (mm) and rate limit (mm/s)."""

    stroke_min_mm: bounded(ge=0.0, le=100.0) = 0.0
    stroke_max_mm: bounded(ge=0.0, le=100.0) = 100.0
    stroke_rate_mm_s: bounded(gt=0.0, le=500.0) = 200.0


DRIVER_TOPICS: dict[str, str] = {
    "feedback_arm_left": "/hdas/feedback_arm_left",
    "feedback_arm_right": "/hdas/feedback_arm_right",
    "feedback_gripper_left": "/hdas/feedback_gripper_left",
    "feedback_gripper_right": "/hdas/feedback_gripper_right",
    "feedback_torso": "/hdas/feedback_torso",
    "feedback_chassis": "/hdas/feedback_chassis",
    "feedback_status_arm_left": "/hdas/feedback_status_arm_left",
    "feedback_status_arm_right": "/hdas/feedback_status_arm_right",
    "feedback_status_torso": "/hdas/feedback_status_torso",
    "feedback_status_chassis": "/hdas/feedback_status_chassis",
    "feedback_status_gripper_left": "/hdas/feedback_status_gripper_left",
    "feedback_status_gripper_right": "/hdas/feedback_status_gripper_right",
    "imu_chassis": "/hdas/imu_chassis",
    "imu_torso": "/hdas/imu_torso",
    "bms": "/hdas/bms",
    "controller": "/controller",
    "control_arm_left": "/motion_control/control_arm_left",
    "control_arm_right": "/motion_control/control_arm_right",
    "control_gripper_left": "/motion_control/control_gripper_left",
    "control_gripper_right": "/motion_control/control_gripper_right",
    "position_control_gripper_left": "/motion_control/position_control_gripper_left",
    "position_control_gripper_right": "/motion_control/position_control_gripper_right",
    "control_torso": "/motion_control/control_torso",
    "control_chassis": "/motion_control/control_chassis",
}


# The stack's user side: the vendor's /motion_target/* names, so existing R1 code drives r1_wbc unchanged,
# and our own topics under /r1_wbc.
USER_TOPICS: dict[str, str] = {
    "target_pose_arm_left": "/motion_target/target_pose_arm_left",
    "target_pose_arm_right": "/motion_target/target_pose_arm_right",
    "target_joint_state_arm_left": "/motion_target/target_joint_state_arm_left",
    "target_joint_state_arm_right": "/motion_target/target_joint_state_arm_right",
    "target_joint_state_torso": "/motion_target/target_joint_state_torso",
    "target_gripper_left": "/r1_wbc/target_gripper_left",
    "target_gripper_right": "/r1_wbc/target_gripper_right",
    "pose_ee_arm_left": "/motion_control/pose_ee_arm_left",
    "pose_ee_arm_right": "/motion_control/pose_ee_arm_right",
    "status": "/r1_wbc/status",
    "diagnostics": "/diagnostics",
    "target_speed_chassis": "/motion_target/target_speed_chassis",
    "cmd_vel": "/cmd_vel",
    "chassis_acc_limit": "/motion_target/chassis_acc_limit",
    "brake_mode": "/motion_target/brake_mode",
    "odom": "/odom",
    "estop": "/r1_wbc/emergency_stop",
    # The vendor's ROS 2 stacks (R1 Pro / R1 Lite clients, INTERFACE.md section 4a).
    "target_position_gripper_left": "/motion_target/target_position_gripper_left",
    "target_position_gripper_right": "/motion_target/target_position_gripper_right",
    "target_speed_torso": "/motion_target/target_speed_torso",
    "chassis_speed": "/motion_control/chassis_speed",
    "pose_floating_base": "/motion_control/pose_floating_base",
}


class SafetyConfig(StrictModel):
    """The safety supervisor's watchdogs and safe states (:mod:`r1_wbc.safety.supervisor`). Times in s.

    ``feedback_timeout``: a group without fresh feedback for this long holds its last commanded pose; a message
    counts as fresh when it arrives within ``feedback_max_latency`` of its driver stamp (same clock);
    ``feedback_lost_timeout``: past this the whole stack enters a damped hold (kp × ``damped_kp_scale``, kd and
    gravity kept); ``gain_ramp_time``: time for kp to go between full and damped; ``stream_timeout``: a stream of
    targets (two or more within this interval) that stops for this long brakes to a stop;
    ``foreign_command_quiet``: after another node publishing on one of our motor topics has gone from the ROS graph,
    how long before we command that group again (from its measured pose); ``fault_release``: a driver fault that the
    driver no longer reports is released by ``/r1_wbc/reset`` only (``reset``) or also once the driver has reported
    no error for ``fault_quiet_time`` (``quiet``).
    """

    feedback_timeout: bounded(gt=0.0, le=1.0) = 0.05
    feedback_max_latency: bounded(gt=0.0, le=10.0) = 0.3
    feedback_lost_timeout: bounded(gt=0.0, le=10.0) = 0.5
    damped_kp_scale: bounded(ge=0.0, le=1.0) = 0.1
    gain_ramp_time: bounded(gt=0.0, le=5.0) = 0.5
    stream_timeout: bounded(gt=0.0, le=10.0) = 0.5
    foreign_command_quiet: bounded(gt=0.0, le=10.0) = 1.0
    fault_release: Literal["reset", "quiet"] = "reset"
    fault_quiet_time: bounded(gt=0.0, le=60.0) = 2.0

    @model_validator(mode="after")
    def _lost_after_stale(self) -> "SafetyConfig":
        if self.feedback_lost_timeout <= self.feedback_timeout:
            raise ValueError(f"feedback_lost_timeout = {self.feedback_lost_timeout} s must exceed feedback_timeout = "
                             f"{self.feedback_timeout} s")
        return self


class IKConfig(StrictModel):
    """Whole-body IK weights (dimensionless), self-collision margin and trigger distance (m)."""

    position_weight: PositiveFloat = 1.0
    orientation_weight: NonNegativeFloat = 0.5
    torso_posture_weight: NonNegativeFloat = 1e-4
    arm_posture_weight: NonNegativeFloat = 1e-6
    torso_motion_weight: NonNegativeFloat = 0.5
    base_motion_weight: NonNegativeFloat = 2.0
    reach_weight: NonNegativeFloat = 0.1
    balance_weight: NonNegativeFloat = 1.0
    torso_static_torque_share: bounded(gt=0.0, le=1.0) = 0.7
    arm_static_torque_share: bounded(gt=0.0, le=1.0) = 0.9
    regularization: bounded(gt=0.0, le=1.0) = 1e-3
    continuity_weight: bounded(ge=0.0, le=1.0) = 0.01
    collision_margin: bounded(ge=0.0, le=0.1) = 0.02
    collision_trigger: bounded(gt=0.0, le=0.5) = 0.08
    collision_pairs: str = "urdf/collisions.json"
    self_collisions: bool = True  # false: no self-collision avoidance (benchmarks, a URDF without geometry)
    static_loads: bool = True  # false: the QP leaves the static loads to the controller's guard (benchmarks)

    def static_torque_share(self, group: str) -> float:
        """The share of ``group``'s torque limits its static loads may take (the torso's, or the arms')."""
        return self.torso_static_torque_share if group == "torso" else self.arm_static_torque_share

    @model_validator(mode="after")
    def _trigger_beyond_margin(self) -> "IKConfig":
        if self.collision_trigger <= self.collision_margin:
            raise ValueError(f"collision_trigger = {self.collision_trigger} m must exceed collision_margin = "
                             f"{self.collision_margin} m")
        return self


class CartesianConfig(StrictModel):
    """Limits of hand target smoothing, per Cartesian axis: m/s, m/s², m/s³ and rad/s, rad/s², rad/s³."""

    linear_velocity: bounded(gt=0.0, le=2.0) = 0.5
    linear_acceleration: bounded(gt=0.0, le=10.0) = 1.0
    linear_jerk: bounded(gt=0.0, le=100.0) = 5.0
    angular_velocity: bounded(gt=0.0, le=5.0) = 1.5
    angular_acceleration: bounded(gt=0.0, le=20.0) = 3.0
    angular_jerk: bounded(gt=0.0, le=200.0) = 15.0
    max_target_age: bounded(gt=0.0, le=10.0) = 0.5  # s; zero stamps are "now"


class TopicsConfig(StrictModel):
    """Topic names, driver side (:data:`DRIVER_TOPICS`) and user side (:data:`USER_TOPICS`); override any by key
    in ``names``. ``prefix`` (e.g. ``/teleoperation``) is prepended to every name. ``chassis_target_type``: the
    type of ``target_speed_chassis`` (TwistStamped on the vendor's ROS 2 stacks, Twist on ROS 1-era bridges);
    ``cmd_vel`` is always Twist."""

    prefix: Annotated[str, Field(pattern=r"^(|/[A-Za-z][A-Za-z0-9_/]*[A-Za-z0-9_])$")] = ""
    names: dict[str, Annotated[str, Field(pattern=r"^/[A-Za-z][A-Za-z0-9_/]*$")]] = Field(default_factory=dict)
    chassis_target_type: Literal["TwistStamped", "Twist"] = "TwistStamped"

    @model_validator(mode="after")
    def _known_keys(self) -> TopicsConfig:
        unknown = sorted(set(self.names) - set(DRIVER_TOPICS) - set(USER_TOPICS))
        if unknown:
            raise ValueError(f"unknown topic keys {unknown}; allowed: {sorted(DRIVER_TOPICS) + sorted(USER_TOPICS)}")
        return self

    def name(self, key: str) -> str:
        """The full topic name for ``key`` (of :data:`DRIVER_TOPICS` or :data:`USER_TOPICS`), prefix included."""
        default = DRIVER_TOPICS[key] if key in DRIVER_TOPICS else USER_TOPICS[key]
        return self.prefix + self.names.get(key, default)


class QoSConfig(StrictModel):
    """Reliability of the controller's subscriptions (user targets and driver feedback) and of its motor command
    publishers. A best-effort subscription connects to best-effort, reliable and transient-local publishers alike
    (a reliable one never connects to a best-effort publisher); a reliable publisher connects to every subscriber.
    Durability is volatile (a transient-local publisher connects to a volatile subscription), depth ``depth``."""

    subscriptions: Literal["best_effort", "reliable"] = "best_effort"
    commands: Literal["reliable", "best_effort"] = "reliable"
    depth: Annotated[int, Field(ge=1, le=1000)] = 10


class ClocksConfig(StrictModel):
    """Whose clocks agree with ours. Staleness is always judged on arrival, on our own monotonic clock; header stamps
    order messages, and count for the latency of feedback (``driver_synchronised``) or the age of user targets
    (``clients_synchronised``) only where the clocks are synchronised with this computer's."""

    driver_synchronised: bool = True
    clients_synchronised: bool = False


class TiltConfig(StrictModel):
    """Where the feedforward takes the direction of gravity from. ``source``: ``imu_chassis`` (the chassis IMU's
    orientation, its frame rotated by ``imu_rpy`` (rad, roll-pitch-yaw) in ``base_link``) or ``upright`` (the base
    level). An IMU reading older than ``safety.feedback_lost_timeout``, or one tilted beyond ``max_tilt`` (rad, from
    vertical: a sensor fault, or a robot that should not be moving), counts as none: the base is taken upright, with
    a warning. The direction used follows the reading through a first-order filter of ``filter_time`` (s), so that
    the feedforward never jumps when the source changes."""

    source: Literal["imu_chassis", "upright"] = "imu_chassis"
    imu_rpy: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = (0.0, 0.0, 0.0)
    max_tilt: bounded(gt=0.0, le=0.6) = 0.35
    filter_time: bounded(ge=0.0, le=2.0) = 0.1


class PlanningConfig(StrictModel):
    """One-shot hand targets through the planner (``r1-wbc planner``). With ``one_shot_targets`` and a planner on
    the graph, a pose target on ``/motion_target/target_pose_arm_*`` that does not continue a stream (none for that
    arm in the last ``stream_window`` s, or the same pose repeated) is sent to the planner; the hand keeps what it
    is doing meanwhile, and then moves along the planned whole-body joint move (synchronised, jerk-limited, its path
    checked for self-collision) and holds there, or, when the planner finds no way, not at all, the planner's
    answer in the status. A target that
    differs from one less than ``stream_window`` s before it is a stream: the live IK tracks it at once. No answer
    within ``timeout`` s, or no planner running: the live IK tracks the target, as without planning.
    ``time_budget``: s for each search (0: the planner's own default)."""

    one_shot_targets: bool = True
    stream_window: bounded(ge=0.0, le=5.0) = 0.5
    timeout: bounded(gt=0.0, le=60.0) = 5.0
    time_budget: bounded(ge=0.0, le=30.0) = 0.0


class PublishConfig(StrictModel):
    """Rates (Hz) of what the controller publishes besides its motor commands, which go out every control tick."""

    gripper_rate_hz: bounded(gt=0.0, le=1000.0) = 100.0       # position_control_gripper_* set points
    hand_pose_rate_hz: bounded(gt=0.0, le=1000.0) = 50.0      # /motion_control/pose_ee_arm_*
    odometry_rate_hz: bounded(gt=0.0, le=1000.0) = 50.0       # /odom
    status_rate_hz: bounded(gt=0.0, le=100.0) = 10.0          # /r1_wbc/status (r1_wbc_msgs/ControllerStatus)
    diagnostics_rate_hz: bounded(gt=0.0, le=10.0) = 1.0       # /diagnostics (diagnostic_msgs/DiagnosticArray)
    graph_check_period: bounded(gt=0.0, le=10.0) = 0.5        # s between looks for other publishers of our motor topics
    graph_settle_time: bounded(ge=0.0, le=30.0) = 2.0         # s after start before our motor publishers are created
    robot_state: bool = True  # /joint_states, /robot_description, /tf, /tf_static (false: another node publishes them)
    joint_states_rate_hz: bounded(gt=0.0, le=1000.0) = 100.0  # /joint_states
    tf_rate_hz: bounded(gt=0.0, le=1000.0) = 50.0             # /tf (odom → base_link and the moving links)

    @model_validator(mode="after")
    def _tf_with_joint_states(self) -> PublishConfig:
        if self.tf_rate_hz > self.joint_states_rate_hz:
            raise ValueError(f"tf_rate_hz = {self.tf_rate_hz} must not exceed joint_states_rate_hz = "
                             f"{self.joint_states_rate_hz} (/tf is sent with /joint_states)")
        return self


class R1Config(StrictModel):
    """The whole stack's configuration. ``control_rate_hz`` is the controller's loop rate (Hz); ``realtime_priority``
    the SCHED_FIFO priority of its loop thread (0: normal scheduling; refused by the OS, the loop runs normally)."""

    control_rate_hz: bounded(ge=10.0, le=1000.0) = 200.0
    realtime_priority: Annotated[int, Field(ge=0, le=99)] = 50
    motor_mode: Annotated[int, Field(ge=0, le=255)] = 0
    gravity_feedforward: bool = Field(
        True, description="send t_ff = g(q); false exists only to show what the feedforward does (tests)")
    base_acceleration_feedforward: bool = Field(
        True, description="t_ff with the gravity felt on the accelerating base, g − a_base; false shows what it does")
    topics: TopicsConfig = Field(default_factory=TopicsConfig)
    torso: JointGroupConfig
    left_arm: JointGroupConfig
    right_arm: JointGroupConfig
    chassis: ChassisConfig = Field(default_factory=ChassisConfig)
    ik: IKConfig = Field(default_factory=IKConfig)
    cartesian: CartesianConfig = Field(default_factory=CartesianConfig)
    gripper: GripperConfig = Field(default_factory=GripperConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    remote: RemoteConfig = Field(default_factory=RemoteConfig)
    battery: BatteryConfig = Field(default_factory=BatteryConfig)
    publish: PublishConfig = Field(default_factory=PublishConfig)
    qos: QoSConfig = Field(default_factory=QoSConfig)
    clocks: ClocksConfig = Field(default_factory=ClocksConfig)
    tilt: TiltConfig = Field(default_factory=TiltConfig)
    planning: PlanningConfig = Field(default_factory=PlanningConfig)
    payloads: dict[Literal["left_arm", "right_arm"], PayloadConfig] = Field(
        default_factory=lambda: {"left_arm": PayloadConfig(), "right_arm": PayloadConfig()})
    ready_pose: dict[Literal["torso", "left_arm", "right_arm"], list[FiniteFloat]]

    def group(self, name: str) -> JointGroupConfig:
        if name not in MOTOR_GROUPS:
            raise KeyError(f"{name!r} is not a motor group; motor groups: {', '.join(MOTOR_GROUPS)}")
        return getattr(self, name)


def _format_location(loc: tuple[Any, ...]) -> str:
    text = ""
    for part in loc:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def _check_against_model(config: R1Config, model: RobotModel) -> list[str]:
    """Problems of ``config`` given the robot: list lengths and operational limits inside the URDF's."""
    problems: list[str] = []
    for group in MOTOR_GROUPS:
        n = len(GROUP_JOINTS[group])
        limits = model.limits(group)
        section = config.group(group)
        for key in ("position_lower", "position_upper", "velocity", "acceleration", "jerk", "torque", "kp", "kd"):
            values = getattr(section, key)
            if len(values) != n:
                problems.append(f"{group}.{key}: needs {n} values (one per joint of {group}), got {len(values)}")
        for key in ("free_drive_kd", "rotor_inertia"):
            values = getattr(section, key)
            if values and len(values) != n:
                problems.append(f"{group}.{key}: needs {n} values or none, got {len(values)}")
        if problems:
            continue
        for i, joint in enumerate(GROUP_JOINTS[group]):
            lo, hi = limits.lower[i], limits.upper[i]
            for key, value in (("position_lower", section.position_lower[i]),
                               ("position_upper", section.position_upper[i])):
                if not lo - 1e-9 <= value <= hi + 1e-9:
                    problems.append(f"{group}.{key}[{i}] ({joint}) = {value}: allowed range "
                                    f"[{lo:.4f}, {hi:.4f}] rad (URDF limits)")
            for key, cap, unit in (("velocity", limits.velocity[i], "rad/s"), ("torque", limits.effort[i], "Nm")):
                value = getattr(section, key)[i]
                if value > cap + 1e-9:
                    problems.append(f"{group}.{key}[{i}] ({joint}) = {value}: allowed range (0, {cap:g}] {unit} "
                                    "(URDF limit)")
    for group, pose in config.ready_pose.items():
        n = len(GROUP_JOINTS[group])
        section = config.group(group)
        if len(pose) != n:
            problems.append(f"ready_pose.{group}: needs {n} values, got {len(pose)}")
            continue
        for i, value in enumerate(pose):
            if len(section.position_lower) == n and not (
                    section.position_lower[i] <= value <= section.position_upper[i]):
                problems.append(f"ready_pose.{group}[{i}] = {value}: allowed range "
                                f"[{section.position_lower[i]}, {section.position_upper[i]}] rad "
                                f"({group}.position_lower/upper)")
    if config.gripper.stroke_min_mm >= config.gripper.stroke_max_mm:
        problems.append(f"gripper.stroke_min_mm = {config.gripper.stroke_min_mm} must be below "
                        f"gripper.stroke_max_mm = {config.gripper.stroke_max_mm}")
    return problems


def read_yaml(path: Path | str) -> Any:
    """The parsed YAML of ``path``, or :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None


def validate(schema: type[SchemaT], data: Any, source: str) -> SchemaT:
    """Validate ``data`` (the parsed YAML of ``source``) against ``schema``, or raise :class:`ConfigError`
    with one line per problem: file, key, what is allowed and the value found."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of keys to values")
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        lines = []
        for error in exc.errors():
            # A whole section's check (its own message names the values) does not repeat the section.
            shown = error["type"] != "missing" and not isinstance(error["input"], dict)
            value = f" (got {error['input']!r})" if shown else ""
            where = _format_location(error["loc"])
            message = error["msg"].removeprefix("Value error, ")
            lines.append(f"{source}: {where + ': ' if where else ''}{message}{value}")
        raise ConfigError("\n".join(lines)) from None


def parse_config(data: Any, source: str, model: RobotModel) -> R1Config:
    """Validate ``data`` into an :class:`R1Config` and check it against the robot model."""
    config = validate(R1Config, data, source)
    problems = _check_against_model(config, model)
    if problems:
        raise ConfigError("\n".join(f"{source}: {p}" for p in problems))
    return config


def load_config(path: Path | str = DEFAULT_CONFIG, model: RobotModel | None = None,
                overrides: dict[str, Any] | None = None) -> R1Config:
    """Load and validate a YAML config file; ``overrides`` (nested dict) are merged over the file first."""
    data = read_yaml(path)
    if overrides:
        data = merge(data if isinstance(data, dict) else {}, overrides)
    return parse_config(data, str(path), model if model is not None else RobotModel())


def merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``base`` with ``overrides`` merged in recursively (mappings merge, other values replace)."""
    merged = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged
