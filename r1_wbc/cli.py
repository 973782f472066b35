"""The ``r1-wbc`` command: ``check``, ``sim`` (the simulated R1) and ``run`` (the controller)."""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

from r1_wbc.config import DEFAULT_CONFIG, DRIVER_TOPICS, ConfigError, load_config
from r1_wbc.model import DEFAULT_URDF, ModelError, RobotModel


def _check(args: argparse.Namespace) -> int:
    """Print what a user needs to know before running; exit 1 if anything needed is missing."""
    ok = True
    lines = [f"python      {platform.python_version()} ({sys.executable})",
             f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '(unset: 0)')}  "
             f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '(unset: SUBNET)')}"]
    try:
        import rclpy
        lines.append(f"rclpy       ok ({Path(rclpy.__file__).parent})")
        rclpy_ok = True
    except ImportError as exc:
        lines.append(f"rclpy       MISSING: {exc}")
        ok = rclpy_ok = False
    try:
        from hdas_msg.msg import MotorControl  # noqa: F401
        lines.append("hdas_msg    ok")
    except ImportError as exc:
        lines.append(f"hdas_msg    MISSING: {exc} (make setup builds it)")
        ok = False
    model = None
    try:
        model = RobotModel(args.urdf)
        lines.append(f"URDF        ok {args.urdf}: {model.nv} joints, total mass {model.total_mass:.2f} kg")
    except ModelError as exc:
        lines.append(f"URDF        FAILED: {exc}")
        ok = False
    if model is not None:
        try:
            config = load_config(args.config, model)
            lines.append(f"config      ok {args.config}: control rate {config.control_rate_hz:g} Hz, "
                         f"topic prefix {config.topics.prefix or '(none)'}")
        except ConfigError as exc:
            lines.append(f"config      FAILED:\n{exc}")
            ok = False
    print("\n".join(lines))
    if rclpy_ok:
        _print_graph(args.wait)
    return 0 if ok else 1


def _print_graph(wait_s: float) -> None:
    import rclpy

    rclpy.init()
    try:
        node = rclpy.create_node("r1_wbc_check")
        print(f"RMW         {rclpy.get_rmw_implementation_identifier()}")
        time.sleep(wait_s)  # discovery takes about a second on a local domain
        seen = {name for name, _types in node.get_topic_names_and_types()}
        driver = sorted(set(DRIVER_TOPICS.values()))
        present = [t for t in driver if t in seen]
        print(f"driver topics seen on the graph after {wait_s:g} s: {len(present)} of {len(driver)}")
        for topic in driver:
            print(f"  {'+' if topic in seen else '-'} {topic}")
        node.destroy_node()
    finally:
        rclpy.shutdown()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="r1-wbc", description="Whole-body control for the Galaxea R1.")
    sub = parser.add_subparsers(dest="command", required=True)

    check = sub.add_parser("check", help="report the environment, model, config and driver topics on the graph")
    check.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="robot URDF (default: %(default)s)")
    check.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="config file (default: %(default)s)")
    check.add_argument("--wait", type=float, default=1.5, help="seconds to wait for ROS discovery (default 1.5)")
    check.set_defaults(func=_check)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
