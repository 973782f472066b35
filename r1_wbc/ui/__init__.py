"""Operator web UI: ``r1-wbc ui`` serves a page that shows the R1 live and commands it (see ``app.py``).

This module imports nothing heavy (no viser, no rclpy): the CLI imports it for every subcommand.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from r1_wbc.robot.config import DEFAULT_CONFIG, ConfigError
from r1_wbc.robot.model import DEFAULT_URDF


def _port(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is outside 0..65535")
    return port


def _positive(upper: float, unit: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not 0.0 < value <= upper:
            raise argparse.ArgumentTypeError(f"{value:g} is outside (0, {upper:g}] {unit}")
        return value
    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``r1-wbc ui`` options to ``parser`` (imports nothing heavy)."""
    parser.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="robot URDF (default: %(default)s)")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="config file (default: %(default)s)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (default %(default)s: this machine only; 0.0.0.0: every network)")
    parser.add_argument("--port", type=_port, default=8080, help="TCP port (default %(default)s; 0: any free one)")
    parser.add_argument("--rate", type=_positive(60.0, "Hz"), default=25.0,
                        help="scene refresh and streaming rate in Hz (default %(default)s)")
    parser.add_argument("--max-linear-speed", type=_positive(1.5, "m/s"), default=0.3,
                        help="base speed at the pad's full reach, m/s (default %(default)s)")
    parser.add_argument("--max-angular-speed", type=_positive(3.0, "rad/s"), default=0.6,
                        help="base turn rate at the pad's full turn, rad/s (default %(default)s)")


def run(args: argparse.Namespace) -> int:
    """Serve the operator page until Ctrl-C."""
    from r1_wbc.ros.runtime import load_robot, spin_node

    model, config = load_robot(args.urdf, args.config)
    chassis = config.chassis
    for option, value, limit, key in (("--max-linear-speed", args.max_linear_speed, chassis.max_linear_speed,
                                       "chassis.max_linear_speed"),
                                      ("--max-angular-speed", args.max_angular_speed, chassis.max_angular_speed,
                                       "chassis.max_angular_speed")):
        if value > limit:
            raise ConfigError(f"{option} {value:g} exceeds {key} = {limit:g} in {args.config}")

    def make():
        from r1_wbc.ui.app import OperatorNode, UIOptions
        from r1_wbc.ui.teleop import PadLimits

        pad = PadLimits(max_linear_m_s=args.max_linear_speed, max_angular_rad_s=args.max_angular_speed)
        return OperatorNode(model, config, UIOptions(args.host, args.port, args.rate, pad))

    try:
        return spin_node(make)
    except OSError as exc:  # the port is taken or the host is not an address of this machine
        import rclpy.logging

        rclpy.logging.get_logger("r1_wbc_ui").error(f"cannot serve the page: {exc}")
        return 2
