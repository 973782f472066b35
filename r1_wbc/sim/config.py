"""Typed configuration of the simulated R1 (``configs/sim.yaml``).

Units: s, Hz, rad, Nm, N·m·s/rad (damping), kg·m² (armature: reflected rotor inertia), mm for gripper strokes.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, model_validator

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


class PublishConfig(StrictModel):
    joint_rate_hz: bounded(ge=1.0, le=1000.0) = 200.0
    imu_rate_hz: bounded(ge=1.0, le=1000.0) = 200.0
    status_rate_hz: bounded(ge=0.1, le=100.0) = 10.0
    bms_rate_hz: bounded(ge=0.1, le=100.0) = 1.0
    controller_rate_hz: bounded(ge=1.0, le=200.0) = 50.0
    delay: bounded(ge=0.0, le=1.0) = 0.0          # s, every feedback topic
    position_noise: bounded(ge=0.0, le=0.01) = 0.0  # rad, std dev
    velocity_noise: bounded(ge=0.0, le=0.1) = 0.0   # rad/s, std dev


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


