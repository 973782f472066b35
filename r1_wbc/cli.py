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
from r1_wbc.sim.config import DEFAULT_SIM_CONFIG


def _check(args: argparse.Namespace) -> int:
    """Print what a user needs to know before running; exit 1 if anything needed is missing."""
    ok = True
    lines = [f"python      {platform.python_version()} ({sys.executable})",
             (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '(unset: 0)')}  "
              f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '(unset: SUBNET)')}")]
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


def _spin(node_factory) -> int:
    """Create a node with ``node_factory()``, spin it until SIGINT or SIGTERM, then stop it cleanly.

    rclpy's own signal handlers are off: they would invalidate the context under a running callback.
    """
    import signal

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = node_factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        node.get_logger().info("shutting down")
    finally:
        if node is not None:
            if hasattr(node, "stop"):
                node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _load(args: argparse.Namespace):
    model = RobotModel(args.urdf)
    return model, load_config(args.config, model)


def _sim(args: argparse.Namespace) -> int:
    """Run the simulated R1 on the driver's topics."""
    from r1_wbc.sim.config import load_sim_config
    from r1_wbc.sim.plant import R1Plant

    model, config = _load(args)
    sim_config = load_sim_config(args.sim_config)

    def make():
        from r1_wbc.ros.sim_node import SimNode

        node = SimNode(R1Plant(model, sim_config), config, sim_config)
        node.start()
        return node

    return _spin(make)


def _run(args: argparse.Namespace) -> int:
    """Run the controller against whatever driver (robot or simulated R1) is on the ROS graph."""
    model, config = _load(args)

    def make():
        from r1_wbc.ros.controller_node import ControllerNode

        return ControllerNode(model, config)

    return _spin(make)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="r1-wbc", description="Whole-body control for the Galaxea R1.")
    sub = parser.add_subparsers(dest="command", required=True)

    check = sub.add_parser("check", help="report the environment, model, config and driver topics on the graph")
    check.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="robot URDF (default: %(default)s)")
    check.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="config file (default: %(default)s)")
    check.add_argument("--wait", type=float, default=1.5, help="seconds to wait for ROS discovery (default 1.5)")
    check.set_defaults(func=_check)

    sim = sub.add_parser("sim", help="run the simulated R1 on the driver's topics (Ctrl-C stops it)")
    sim.add_argument("--sim-config", type=Path, default=DEFAULT_SIM_CONFIG,
                     help="simulator config (default: %(default)s)")
    run = sub.add_parser("run", help="run the controller against the driver on the ROS graph (Ctrl-C stops it)")
    for command, func in ((sim, _sim), (run, _run)):
        command.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="robot URDF (default: %(default)s)")
        command.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                             help="config file (default: %(default)s)")
        command.set_defaults(func=func)

    from r1_wbc import ui

    ui_parser = sub.add_parser("ui", help="serve the operator web page: the robot live, draggable hands, controls")
    ui.add_arguments(ui_parser)
    ui_parser.set_defaults(func=ui.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, ModelError) as exc:
        print(f"r1-wbc {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
