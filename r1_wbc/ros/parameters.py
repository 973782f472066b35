"""The controller's configuration as ROS 2 parameters, and ``r1-wbc params --dump``.

Every key of ``configs/r1.yaml`` is a parameter of the ``r1_wbc`` node under its dotted name (``left_arm.kp``,
``chassis.max_linear_speed``, ``publish.tf_rate_hz``; :mod:`r1_wbc.robot.tuning`). The live ones
(:data:`r1_wbc.robot.tuning.LIVE`: gains, chassis speed and acceleration limits, the rates of /joint_states and
/tf) can be set while it runs; the others are read-only. A change is validated as a config file is, with the same
models and messages (the source named ``parameters``); refused, it changes nothing and the refusal says why.
Accepted, the callback only stores it: a :class:`~r1_wbc.control.commands.Retune` in the controller's queue (the next
tick takes it: gains ramped over ``safety.gain_ramp_time``, chassis limits at once) and the new rates for the robot
state publisher. :func:`dump` writes the live values back as a config file that loads into the same configuration.
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python

from r1_wbc.control.commands import Retune
from r1_wbc.robot.config import ConfigError, R1Config, parse_config
from r1_wbc.robot.model import RobotModel
from r1_wbc.robot.tuning import LIVE, flatten, retuned, unflatten
from r1_wbc.ros.robot_state import RobotStatePublisher

SOURCE = "parameters"
LIVE_NOTE = "configs/r1.yaml key; live: validated like the file, applied on the next tick (gains ramped)"
FIXED_NOTE = "configs/r1.yaml key; fixed while running (restart with --config to change it)"


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, (array, tuple)) else value


class ConfigParameters:
    """Declares ``config`` as parameters of ``node``; accepted changes go to ``queue`` (the controller's command
    queue) and their rates to ``robot_state``."""

    def __init__(self, node: Node, robot: RobotModel, config: R1Config, queue: Callable[[Retune], None],
                 robot_state: RobotStatePublisher | None) -> None:
        self.robot = robot
        self.config = config  # the latest accepted (executor thread)
        self.queue = queue
        self.robot_state = robot_state
        values = flatten(config)
        self.names = frozenset(values)
        for name, value in values.items():
            node.declare_parameter(name, value, ParameterDescriptor(
                description=LIVE_NOTE if name in LIVE else FIXED_NOTE, read_only=name not in LIVE,
                dynamic_typing=True))
        node.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        changes = {p.name: _plain(p.value) for p in parameters if p.name in self.names}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            config = retuned(self.config, changes, SOURCE, self.robot)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = config
        self.queue(Retune(config, tuple(sorted(changes))))
        if self.robot_state is not None:
            self.robot_state.set_rates(config.publish)
        return SetParametersResult(successful=True)


def _call(node: Node, service_type, name: str, request, timeout: float):
    client = node.create_client(service_type, name)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            raise ConfigError(f"{name}: no such service (is r1-wbc run on this ROS domain?)")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        if not future.done():
            raise ConfigError(f"{name}: no answer within {timeout:g} s")
        return future.result()
    finally:
        node.destroy_client(client)


def dump(path: Path, robot: RobotModel, node_name: str = "/r1_wbc", timeout: float = 5.0) -> R1Config:
    """Write the configuration parameters of the controller ``node_name`` to ``path`` as a config file (checked by
    loading it back first); returns that configuration. :class:`ConfigError` when the node cannot be reached."""
    rclpy.init()
    try:
        node = rclpy.create_node(f"r1_wbc_params_{int(time.monotonic() * 1e3) % 100000}")
        sections = set(R1Config.model_fields)
        listed = _call(node, ListParameters, f"{node_name}/list_parameters", ListParameters.Request(), timeout)
        names = [name for name in listed.result.names if name.split(".")[0] in sections]
        got = _call(node, GetParameters, f"{node_name}/get_parameters", GetParameters.Request(names=names), timeout)
        values = {name: parameter_value_to_python(value) for name, value in zip(names, got.values)}
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    data = unflatten(values)
    config = parse_config(data, f"{node_name} {SOURCE}", robot)
    header = f"# r1_wbc configuration: the parameters of {node_name} at {time.strftime('%Y-%m-%d %H:%M:%S')}\n"
    path.write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
    return config
