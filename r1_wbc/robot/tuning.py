"""The configuration as flat, named values (the controller's ROS 2 parameters), and which of them may change while
it runs.

Every leaf of an :class:`R1Config` has the dotted path of its key in ``configs/r1.yaml``: ``left_arm.kp``,
``chassis.max_linear_speed``, ``payloads.left_arm.com``, ``topics.names.odom``. Lists stay whole values; empty
lists and mappings have no leaf (their defaults restore them). :func:`flatten` and :func:`unflatten` are inverse,
so a set of values written back as YAML loads into the same configuration.

:data:`LIVE` are the keys a running controller takes (:func:`retuned` validates a change of them exactly as a file
is validated: the same models and messages). They are the gains, the chassis' speed and acceleration limits,
the rates of /joint_states and /tf, the remote's stick mapping and the battery levels. The others shape what is
planned and checked in flight (joint limits, the output guard's bounds), the loop itself (its rate, topics, QoS) or
the IK: they change only with a restart.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from r1_wbc.robot.config import ConfigError, R1Config, parse_config
from r1_wbc.robot.model import ARMS, MOTOR_GROUPS, RobotModel

LIVE: frozenset[str] = frozenset(
    {f"{group}.{key}" for group in MOTOR_GROUPS for key in ("kp", "kd")}
    | {f"{arm}.free_drive_kd" for arm in ARMS}
    | {f"chassis.{key}" for key in ("max_linear_speed", "max_angular_speed", "acceleration_x", "acceleration_y",
                                    "acceleration_yaw", "command_timeout")}
    | {"publish.joint_states_rate_hz", "publish.tf_rate_hz"}
    | {f"remote.{key}" for key in ("input_full_scale", "input_limit", "dead_zone", "expo")}
    | {f"remote.{twist}.{key}" for twist in ("vx", "vy", "omega") for key in ("axis", "sign", "full_scale")}
    | {f"battery.{key}" for key in ("warning_charge", "critical_charge", "warning_period", "stale_timeout")})

Value = bool | int | float | str | list


def flatten(config: R1Config) -> dict[str, Value]:
    """Every leaf of ``config`` by its dotted key path (tuples as lists), in the order of the schema."""
    values: dict[str, Value] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(f"{prefix}{key}.", value)
        elif isinstance(node, (list, tuple)):
            if node:
                values[prefix[:-1]] = list(node)
        else:
            values[prefix[:-1]] = node

    walk("", config.model_dump())
    return values


def unflatten(values: Mapping[str, Any]) -> dict[str, Any]:
    """The nested mapping (the layout of ``configs/r1.yaml``) of dotted ``values``."""
    nested: dict[str, Any] = {}
    for path, value in values.items():
        node = nested
        *parents, leaf = path.split(".")
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return nested


def retuned(config: R1Config, changes: Mapping[str, Any], source: str, model: RobotModel) -> R1Config:
    """``config`` with ``changes`` (dotted keys of :data:`LIVE`) applied, validated as a file named ``source`` would
    be; :class:`ConfigError` (with the file's messages) when a value is out of range or a key is not live."""
    fixed = sorted(set(changes) - LIVE)
    if fixed:
        raise ConfigError(f"{source}: {', '.join(fixed)}: fixed while running (restart with --config to change)")
    values = flatten(config)
    values.update(changes)
    return parse_config(unflatten(values), source, model)
