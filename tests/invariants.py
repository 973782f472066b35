"""What every motor command must satisfy, checked against the limits as the files state them.

A second implementation, for the tests and ``bench/soak.py``: ``configs/r1.yaml`` is read as plain YAML and the
URDF's ``<limit>`` elements as XML, with none of r1_wbc's config, model or guard code, so that a limit the
controller's own objects carry wrongly (or a guard that checks what it clamps to) cannot agree with itself here.

Per joint of a group, in the driver's order (``<group>_joint1..n``), a command ``(p_des, v_des, kp, kd, t_ff)``
sent ``period`` s after the previous one of the group must have

- every value finite;
- ``|t_ff| <= min(torque, effort)``: the configured (rated) torque and the URDF's effort (peak), Nm;
- ``|v_des| <= min(velocity, URDF velocity)``, rad/s;
- ``0 <= kp <= kp configured`` and ``0 <= kd <= kd configured``;
- where ``kp > 0`` (the motor follows ``p_des``): ``p_des`` inside the URDF's range, and inside the configured one
  or, where the previous command's ``p_des`` was outside it (a hold started at a measured pose out there), no
  further out than that;
- ``|p_des - previous p_des| <= velocity * period`` (no jump between ticks).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
CONFIG_FILE = REPO / "configs" / "r1.yaml"
URDF_FILE = REPO / "urdf" / "r1.urdf"
GROUP_SIZES = {"torso": 4, "left_arm": 6, "right_arm": 6}
FIELDS = ("p_des", "v_des", "kp", "kd", "t_ff")


@dataclass(frozen=True)
class GroupLimits:
    """One group's limits per joint (driver order): ranges (rad), velocity (rad/s), torque (Nm), gains."""

    joints: tuple[str, ...]
    lower: np.ndarray       # configured range
    upper: np.ndarray
    hard_lower: np.ndarray  # the URDF's range
    hard_upper: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray
    kp: np.ndarray
    kd: np.ndarray


def _config_data(config: Path | dict) -> dict:
    return config if isinstance(config, dict) else yaml.safe_load(Path(config).read_text())


def load_limits(config: Path | dict = CONFIG_FILE, urdf_file: Path = URDF_FILE) -> dict[str, GroupLimits]:
    """The limits of torso and arms from ``config`` (a config file, or its data as a plain dict: a test's own
    variant) and ``urdf_file`` (its joints' ``<limit>``)."""
    config = _config_data(config)
    urdf = {joint.get("name"): joint.find("limit") for joint in ElementTree.parse(urdf_file).getroot().iter("joint")}
    limits = {}
    for group, size in GROUP_SIZES.items():
        joints = tuple(f"{group}_joint{i}" for i in range(1, size + 1))
        section = {key: np.asarray(config[group][key], float)
                   for key in ("position_lower", "position_upper", "velocity", "torque", "kp", "kd")}
        urdf_value = {key: np.array([float(urdf[j].get(key)) for j in joints])
                      for key in ("lower", "upper", "velocity", "effort")}
        limits[group] = GroupLimits(joints, section["position_lower"], section["position_upper"],
                                    urdf_value["lower"], urdf_value["upper"],
                                    np.minimum(section["velocity"], urdf_value["velocity"]),
                                    np.minimum(section["torque"], urdf_value["effort"]), section["kp"], section["kd"])
    return limits


def violations(limits: GroupLimits, command: dict[str, np.ndarray], previous_p_des: np.ndarray | None,
               period: float, tolerance: float = 1e-5) -> list[str]:
    """What ``command`` (the five fields of ``FIELDS``) breaks, given the ``p_des`` sent ``period`` s before
    (``None``: the first command, whose step is not checked); empty if nothing."""
    values = {key: np.asarray(command[key], float) for key in FIELDS}
    broken = [f"{key} not finite: {values[key].tolist()}" for key in FIELDS if not np.isfinite(values[key]).all()]
    if broken:
        return broken
    p, kp = values["p_des"], values["kp"]
    follows = kp > 0.0
    lower, upper = limits.lower, limits.upper
    if previous_p_des is not None:  # out there already: not further out
        lower, upper = np.minimum(lower, previous_p_des), np.maximum(upper, previous_p_des)
    excess = {
        "|t_ff| above the torque limit": np.abs(values["t_ff"]) - limits.torque,
        "|v_des| above the velocity limit": np.abs(values["v_des"]) - limits.velocity,
        "kp negative": -kp, "kp above the configured": kp - limits.kp,
        "kd negative": -values["kd"], "kd above the configured": values["kd"] - limits.kd,
        "p_des outside the URDF range": np.where(follows, np.maximum(limits.hard_lower - p, p - limits.hard_upper),
                                                 -np.inf),
        "p_des outside the configured range": np.where(follows, np.maximum(lower - p, p - upper), -np.inf),
    }
    if previous_p_des is not None:
        excess["|Δp_des| above velocity × period"] = np.abs(p - previous_p_des) - limits.velocity * period
    return [f"{limits.joints[i]}: {what} by {amount[i]:.3g}"
            for what, amount in excess.items() for i in np.flatnonzero(amount > tolerance)]


@dataclass(frozen=True)
class ChassisLimits:
    """Steering angle (rad, ±), steering rate (rad/s), wheel rim speed (m/s), from the config's ``chassis:``."""

    steering: float
    rate: float
    wheel_speed: float


def load_chassis_limits(config: Path | dict = CONFIG_FILE) -> ChassisLimits:
    chassis = _config_data(config)["chassis"]
    return ChassisLimits(float(chassis["steering_limit"]), float(chassis["steering_rate"]),
                         float(chassis["max_wheel_speed"]))


def chassis_violations(limits: ChassisLimits, steering: np.ndarray, wheel_speed: np.ndarray,
                       previous_steering: np.ndarray | None, period: float, tolerance: float = 1e-5) -> list[str]:
    """What a chassis command breaks: finite, ``|angle| <= steering``, ``|speed| <= wheel_speed`` and each angle's
    step within ``rate * period`` of the previous command's (``None``: not checked)."""
    steering, wheel_speed = np.asarray(steering, float), np.asarray(wheel_speed, float)
    if not (np.isfinite(steering).all() and np.isfinite(wheel_speed).all()):
        return [f"chassis command not finite: {steering.tolist()} {wheel_speed.tolist()}"]
    excess = {"|steering angle| beyond the limit": np.abs(steering) - limits.steering,
              "|wheel speed| beyond the limit": np.abs(wheel_speed) - limits.wheel_speed}
    if previous_steering is not None:
        excess["steering step beyond rate × period"] = np.abs(steering - previous_steering) - limits.rate * period
    return [f"module {i + 1}: {what} by {amount[i]:.3g}" for what, amount in excess.items()
            for i in np.flatnonzero(amount > tolerance)]
