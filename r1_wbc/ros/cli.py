"""The ``r1-wbc`` command: ``check``, ``sim`` (the simulated R1), ``run`` (the controller), ``task``, ``demo``,
``record``, ``ui`` and ``params`` (the controller's live parameters written back as a config file)."""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

from r1_wbc.robot.config import DEFAULT_CONFIG, DRIVER_TOPICS, SIM_HOST_CONFIG, ConfigError, load_config, read_yaml
from r1_wbc.robot.model import DEFAULT_URDF, ModelError, RobotModel
from r1_wbc.ros.runtime import load_robot, spin_node
from r1_wbc.sim.config import DEFAULT_SIM_CONFIG
from r1_wbc.tasks.schema import DEMO_TASK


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


def _sim(args: argparse.Namespace) -> int:
    """Run the simulated R1 on the driver's topics."""
    from r1_wbc.sim.config import load_sim_config
    from r1_wbc.sim.plant import R1Plant

    model, config = load_robot(args.urdf, args.config)
    sim_config = load_sim_config(args.sim_config)

    def make():
        from r1_wbc.sim.driver_node import SimNode

        node = SimNode(R1Plant(model, sim_config), config, sim_config)
        node.start()
        return node

    return spin_node(make, events_executor=True)


def _run(args: argparse.Namespace) -> int:
    """Run the controller against whatever driver (robot or simulated R1) is on the ROS graph."""
    model, config = load_robot(args.urdf, args.config)

    def make():
        from r1_wbc.ros.controller_node import ControllerNode

        node = ControllerNode(model, config)
        node.start()
        return node

    return spin_node(make, events_executor=True)


def _planner(args: argparse.Namespace) -> int:
    """Serve whole-body goal configurations (``/r1_wbc/check_reach``) from the controller's ``/joint_states``."""
    model, config = load_robot(args.urdf, args.config)

    def make():
        from r1_wbc.ros.planner_node import PlannerNode

        return PlannerNode(model, config, compile_constraints=not args.no_compile)

    return spin_node(make)


def _record(args: argparse.Namespace) -> int:
    """Record every topic on the graph (or ``--topics``) to an MCAP file until Ctrl-C or ``--duration``."""
    from r1_wbc.ros.recorder import RecorderNode

    path = args.output if args.output.suffix == ".mcap" else args.output / "recording.mcap"
    path.parent.mkdir(parents=True, exist_ok=True)
    return spin_node(lambda: RecorderNode(path, args.topics), duration=args.duration)


def _params(args: argparse.Namespace) -> int:
    """Write the running controller's configuration parameters (live values included) to a config file."""
    from r1_wbc.ros.parameters import dump

    dump(args.dump, RobotModel(args.urdf), args.node, args.timeout)
    print(f"wrote the parameters of {args.node} to {args.dump} (load it with --config {args.dump})")
    return 0


def _session_options(args: argparse.Namespace, **extra):
    from r1_wbc.ros.task_session import SessionOptions

    return SessionOptions(runs_dir=args.runs_dir, config_path=args.config, urdf_path=args.urdf,
                          record=not args.no_record, ready_timeout=args.ready_timeout, **extra)


def _task(args: argparse.Namespace) -> int:
    """Run a task file against the controller on the ROS graph (the simulated R1 or a robot)."""
    from r1_wbc.ros.task_session import run_task
    from r1_wbc.tasks.schema import load_task

    model, config = load_robot(args.urdf, args.config)
    task = load_task(args.file, config, model)
    return run_task(task, model, config, _session_options(args))


def _demo(args: argparse.Namespace) -> int:
    """Start the simulated R1 and the controller, run the demo task, stop everything, print the summary."""
    from r1_wbc.ros.task_session import run_task
    from r1_wbc.tasks.schema import load_task

    model, config = load_robot(args.urdf, args.config)
    task = load_task(args.task, config, model)
    overrides = None if args.strict_timing else read_yaml(SIM_HOST_CONFIG)
    if overrides is not None:
        load_config(args.config, model, overrides)  # the merged config validated before anything starts
        print(f"safety timing for a simulator on this computer: {SIM_HOST_CONFIG} merged over {args.config} "
              "(--strict-timing: as configured)", flush=True)
    ui_args = ["--port", str(args.ui_port)] if args.ui else []
    if args.ui:
        print(f"operator page (while the demo runs): http://127.0.0.1:{args.ui_port}", flush=True)
    return run_task(task, model, config, _session_options(args, start_stack=True, sim_config_path=args.sim_config,
                                                         ui_args=ui_args, config_overrides=overrides))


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
    planner = sub.add_parser("planner", help="serve /r1_wbc/check_reach: can the hands reach these poses (and from "
                             "where)? With it running, the controller plans one-shot hand targets and serves "
                             "/r1_wbc/plan_hands (Ctrl-C stops it)")
    planner.add_argument("--no-compile", action="store_true",
                         help="do not compile the solver's constraints to machine code (needs no C compiler; slower)")
    for command, func in ((sim, _sim), (run, _run), (planner, _planner)):
        command.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="robot URDF (default: %(default)s)")
        command.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                             help="config file (default: %(default)s)")
        command.set_defaults(func=func)

    from r1_wbc import ui

    ui_parser = sub.add_parser("ui", help="serve the operator web page: the robot live, draggable hands, controls")
    ui.add_arguments(ui_parser)
    ui_parser.set_defaults(func=ui.run)

    task = sub.add_parser("task", help="run a task file against the controller on the ROS graph (sim or robot)")
    task.add_argument("file", type=Path, help="task file (YAML, see tasks/ and the README)")
    demo = sub.add_parser("demo", help="start the simulated R1 and the controller, run the demo task, summarise")
    demo.add_argument("--task", type=Path, default=DEMO_TASK, help="task file to run (default: %(default)s)")
    demo.add_argument("--sim-config", type=Path, default=DEFAULT_SIM_CONFIG,
                      help="simulator config (default: %(default)s)")
    demo.add_argument("--strict-timing", action="store_true",
                      help="the feedback watchdog's thresholds as configured, not those of configs/sim_host.yaml "
                      "(a stall of this computer then pauses the demo)")
    demo.add_argument("--ui", action="store_true", help="also serve the operator web UI (r1-wbc ui)")
    demo.add_argument("--ui-port", type=int, default=8080, help="port of the web UI with --ui (default 8080)")
    for command, func in ((task, _task), (demo, _demo)):
        command.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="robot URDF (default: %(default)s)")
        command.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                             help="config file (default: %(default)s)")
        command.add_argument("--runs-dir", type=Path, default=Path("runs"),
                             help="where run folders are written (default: ./runs)")
        command.add_argument("--no-record", action="store_true", help="no recording, figure or topic census")
        command.add_argument("--ready-timeout", type=float, default=60.0,
                             help="seconds to wait for the controller to be ready (default 60)")
        command.set_defaults(func=func)

    record = sub.add_parser("record", help="record every topic on the ROS graph to MCAP (Ctrl-C stops it)")
    record.add_argument("--output", type=Path, default=Path("runs") / time.strftime("%Y%m%d-%H%M%S-record"),
                        help="an .mcap file, or a folder for recording.mcap (default: runs/<date-time>-record)")
    record.add_argument("--topics", nargs="+", metavar="TOPIC", help="record only these topics")
    record.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    record.set_defaults(func=_record)

    params = sub.add_parser("params", help="write the running controller's parameters to a config file")
    params.add_argument("--dump", type=Path, required=True, metavar="FILE",
                        help="the config file to write (YAML, loads with --config)")
    params.add_argument("--node", default="/r1_wbc", help="the controller node (default: %(default)s)")
    params.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="robot URDF (default: %(default)s)")
    params.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the node (default 5)")
    params.set_defaults(func=_params)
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
