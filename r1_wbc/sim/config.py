"""Typed configuration of the simulated R1 (``configs/sim.yaml``).

Units: s, Hz, rad, Nm, N·m·s/rad (damping), kg·m² (armature: reflected rotor inertia), mm for gripper strokes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from r1_wbc.robot.config import (
    REPO_ROOT,
    FiniteFloat,
    NonNegativeFloat,
    PositiveFloat,
    StrictModel,
    bounded,
    read_yaml,
    validate,
)
from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS

DEFAULT_SIM_CONFIG = REPO_ROOT / "configs" / "sim.yaml"


class JointPhysics(StrictModel):
    """Passive joint properties, per joint in driver order."""

    damping: list[NonNegativeFloat]
    friction: list[NonNegativeFloat]
    armature: list[NonNegativeFloat]


class ChassisPhysics(StrictModel):
    steering_rate: PositiveFloat = 3.1416      # rad/s
    steering_limit: PositiveFloat = 1.5708     # rad
    wheel_time_constant: PositiveFloat = 0.05  # s, first-order lag of wheel speed to v_des
    wheel_radius: PositiveFloat = 0.07         # m
    # In /controller mode 2: false, the driver executes the host's chassis commands (it only reports the sticks,
    # the vendor's layer above it drove the base from them); true, it ignores them (a driver that drives the
    # chassis from the remote itself; the simulated one then holds the base still).
    remote_ignores_host: bool = False


# The driver's groups (its topic suffixes) and the plant's group each stands for.
DRIVER_GROUPS = {"arm_left": "left_arm", "arm_right": "right_arm", "torso": "torso", "chassis": "steering",
                 "gripper_left": "left_gripper", "gripper_right": "right_gripper"}
# Every topic the simulated driver publishes, by its key in r1_wbc.robot.config.DRIVER_TOPICS.
JOINT_FEEDBACK_KEYS = ("feedback_arm_left", "feedback_arm_right", "feedback_torso", "feedback_chassis",
                       "feedback_gripper_left", "feedback_gripper_right")
STATUS_KEYS = tuple(f"feedback_status_{group}" for group in DRIVER_GROUPS)
IMU_KEYS = ("imu_chassis", "imu_torso")
FEEDBACK_KEYS = (*JOINT_FEEDBACK_KEYS, *IMU_KEYS, "bms", "controller", *STATUS_KEYS)
RateHz = bounded(ge=0.1, le=1000.0)


class PublishConfig(StrictModel):
    """What the simulated driver publishes, how, and when.

    Rates (Hz) by topic group, each topic's own in ``topic_rates`` (key → Hz) where given. ``reliability``: the QoS
    of every driver topic (a reliable subscription does not connect to a best-effort publisher). ``clock_offset``
    (s) is added to every stamp the driver publishes (3.0: the driver's clock 3 s ahead of this machine's).
    ``missing``: topic keys the driver does not publish at all. ``disabled_until_commanded``: each group's status
    lists its joints with error code 1 ("disabled") until the group's first valid command arrives.
    """

    joint_rate_hz: RateHz = 500.0          # arm, torso, gripper, chassis feedback
    imu_rate_hz: RateHz = 200.0
    status_rate_hz: bounded(ge=0.1, le=100.0) = 10.0
    bms_rate_hz: bounded(ge=0.1, le=100.0) = 1.0
    controller_rate_hz: bounded(ge=0.1, le=200.0) = 50.0
    topic_rates: dict[str, RateHz] = Field(default_factory=dict)
    base_pose_rate_hz: RateHz = 200.0      # /sim/base_pose (the test API, not the driver)
    reliability: Literal["reliable", "best_effort"] = "reliable"
    clock_offset: bounded(ge=-86400.0, le=86400.0) = 0.0
    missing: list[str] = Field(default_factory=list)
    disabled_until_commanded: bool = False
    delay: bounded(ge=0.0, le=1.0) = 0.0          # s, every feedback topic
    position_noise: bounded(ge=0.0, le=0.01) = 0.0  # rad, std dev
    velocity_noise: bounded(ge=0.0, le=0.1) = 0.0   # rad/s, std dev

    @field_validator("topic_rates", "missing")
    @classmethod
    def _known_topics(cls, value: dict | list) -> dict | list:
        unknown = sorted(set(value) - set(FEEDBACK_KEYS))
        if unknown:
            raise ValueError(f"unknown topic keys {unknown}; allowed: {', '.join(FEEDBACK_KEYS)}")
        return value

    def rate(self, key: str) -> float:
        """The publishing rate (Hz) of feedback topic ``key``."""
        if key in self.topic_rates:
            return self.topic_rates[key]
        if key in STATUS_KEYS:
            return self.status_rate_hz
        if key in IMU_KEYS:
            return self.imu_rate_hz
        if key == "bms":
            return self.bms_rate_hz
        if key == "controller":
            return self.controller_rate_hz
        return self.joint_rate_hz

    def published(self) -> tuple[str, ...]:
        """The feedback topic keys the driver publishes (all but the ``missing`` ones)."""
        return tuple(key for key in FEEDBACK_KEYS if key not in self.missing)


class BatteryConfig(StrictModel):
    capacity_wh: PositiveFloat = 1000.0
    initial_charge: bounded(gt=0.0, le=100.0) = 95.0  # %
    full_voltage: PositiveFloat = 54.6          # V
    empty_voltage: PositiveFloat = 42.0         # V
    idle_power_w: NonNegativeFloat = 80.0       # W drawn by computers and drivers
    internal_resistance: NonNegativeFloat = 0.05  # ohm


class SimConfig(StrictModel):
    physics_step: bounded(ge=1e-4, le=0.005) = 0.001  # s
    initial_pose: dict[str, list[FiniteFloat]]
    initial_stroke_mm: bounded(ge=0.0, le=100.0) = 0.0
    gripper_speed_mm_s: PositiveFloat = 100.0
    torso: JointPhysics
    arm: JointPhysics
    chassis: ChassisPhysics = Field(default_factory=ChassisPhysics)
    publish: PublishConfig = Field(default_factory=PublishConfig)
    battery: BatteryConfig = Field(default_factory=BatteryConfig)
    # rad: the floor's roll (about x) and pitch (about y), the base's wheels on it (a ramp, an uneven lab floor)
    floor_tilt: tuple[bounded(ge=-0.35, le=0.35), bounded(ge=-0.35, le=0.35)] = (0.0, 0.0)
    seed: int = 0

    @model_validator(mode="after")
    def _sizes(self) -> SimConfig:
        for group, pose in self.initial_pose.items():
            if group not in MOTOR_GROUPS:
                raise ValueError(f"initial_pose.{group}: unknown group; allowed: {', '.join(MOTOR_GROUPS)}")
            if len(pose) != len(GROUP_JOINTS[group]):
                raise ValueError(f"initial_pose.{group}: needs {len(GROUP_JOINTS[group])} values, got {len(pose)}")
        for name, size in (("torso", 4), ("arm", 6)):
            for key in ("damping", "friction", "armature"):
                values = getattr(getattr(self, name), key)
                if len(values) != size:
                    raise ValueError(f"{name}.{key}: needs {size} values (one per joint), got {len(values)}")
        return self

    def physics(self, group: str) -> JointPhysics:
        return self.torso if group == "torso" else self.arm


def load_sim_config(path: Path | str = DEFAULT_SIM_CONFIG) -> SimConfig:
    """Load and validate ``configs/sim.yaml`` (or another file); raises :class:`ConfigError`."""
    return validate(SimConfig, read_yaml(path), str(path))


