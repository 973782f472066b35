"""A run of a task file: ``r1-wbc task`` (against whatever controller is on the graph) and ``r1-wbc demo`` (which
first starts the simulated R1 and the controller as processes of its own).

Every run writes a folder ``<runs>/<date>-<time>-<task>/`` holding ``recording.mcap`` (every topic, recorded by an
``r1-wbc record`` process), ``figure.png``, ``summary.json`` and, for the demo, the processes' logs and the
``config.yaml`` its processes ran with (the config file with ``configs/sim_host.yaml`` merged in). Children are
stopped with SIGINT (then SIGKILL after 10 s) however the run ends, Ctrl-C included; the recorder first, so that
its file is complete.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TextIO

import rclpy
import yaml
from rclpy.signals import SignalHandlerOptions

from r1_wbc.records.recording import RecordingError, census
from r1_wbc.robot.config import DEFAULT_CONFIG, R1Config, merge, read_yaml
from r1_wbc.robot.model import RobotModel
from r1_wbc.ros.run_data import read_run
from r1_wbc.ros.task_link import LinkError, RosRobotLink
from r1_wbc.tasks.report import loop_summary, plot_run, summary_table, write_summary
from r1_wbc.tasks.runner import Measurement, StepResult, TaskRunner, format_measurement
from r1_wbc.tasks.schema import Step, Task

STOP_TIMEOUT = 10.0  # s a child gets to exit after SIGINT
RECORDER_NODE = "r1_wbc_recorder"


@dataclass
class SessionOptions:
    """How to run: where run folders go, which processes to start beside the task, how long to wait for them."""

    runs_dir: Path = Path("runs")
    config_path: Path | None = None
    config_overrides: dict | None = None  # merged over config_path for the processes started (the demo's timing)
    urdf_path: Path | None = None
    start_stack: bool = False           # the demo: start the simulated R1 and the controller
    sim_config_path: Path | None = None
    record: bool = True
    ui_args: list[str] = field(default_factory=list)  # non-empty: start ``r1-wbc ui`` with these arguments
    ready_timeout: float = 60.0


class Children:
    """The child processes of a run (``python -m r1_wbc.ros.cli ...``), each logging to ``<folder>/<name>.log``."""

    def __init__(self, folder: Path, out: TextIO) -> None:
        self.folder = folder
        self.out = out
        self.processes: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *args: str) -> None:
        log_path = self.folder / f"{name}.log"
        with open(log_path, "w") as log:
            process = subprocess.Popen([sys.executable, "-m", "r1_wbc.ros.cli", *args], stdout=log,
                                       stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=dict(os.environ),
                                       start_new_session=True)  # Ctrl-C reaches us only: we stop them in order
        self.processes[name] = process
        self.out.write(f"started r1-wbc {args[0]} (pid {process.pid}), log {log_path}\n")

    def check(self) -> None:
        """Raise LinkError when a child has exited."""
        for name, process in self.processes.items():
            if process.poll() is not None:
                tail = (self.folder / f"{name}.log").read_text()[-2000:]
                raise LinkError(f"r1-wbc {name} exited with code {process.returncode}:\n{tail}")

    def stop(self, name: str) -> None:
        process = self.processes.pop(name, None)
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()

    def stop_all(self) -> None:
        for name in ["record", *[n for n in reversed(self.processes) if n != "record"]]:
            self.stop(name)


class ProgressDisplay:
    """Step k of n, the current error against the criterion, the time: one rewritten line on a terminal, a line
    every ``period`` seconds otherwise, and a final line per step."""

    def __init__(self, out: TextIO, period: float = 2.0) -> None:
        self.out = out
        self.tty = out.isatty()
        self.period = period
        self._last = 0.0

    def __call__(self, index: int, total: int, step: Step, measurement: Measurement | None, elapsed: float) -> None:
        line = f"[{index}/{total}] {step.label}: {format_measurement(measurement)}  {elapsed:.1f} s"
        if self.tty:
            self.out.write("\r\033[K" + line)
            self.out.flush()
        elif time.monotonic() - self._last >= self.period:
            self._last = time.monotonic()
            self.out.write(line + "\n")
            self.out.flush()

    def finished(self, result: StepResult, total: int) -> None:
        verdict = "passed" if result.passed else "FAILED"
        error = format_measurement(result.measurement) if result.measurement else "-"
        prefix = "\r\033[K" if self.tty else ""
        self.out.write(f"{prefix}[{result.index}/{total}] {result.label}: {verdict} in {result.duration_s:.1f} s, "
                       f"{error}{': ' + result.message if result.message else ''}\n")
        self.out.flush()


def run_folder(runs_dir: Path, task_name: str) -> Path:
    """A new folder ``<runs_dir>/<YYYYmmdd-HHMMSS>-<task name>`` (a suffix keeps it unique)."""
    slug = re.sub(r"[^A-Za-z0-9_-]+", "-", task_name).strip("-") or "task"
    base = runs_dir / f"{time.strftime('%Y%m%d-%H%M%S')}-{slug}"
    folder, n = base, 1
    while folder.exists():
        n += 1
        folder = base.with_name(f"{base.name}-{n}")
    folder.mkdir(parents=True)
    return folder


def _common_args(options: SessionOptions) -> list[str]:
    args = []
    if options.config_path is not None:
        args += ["--config", str(options.config_path)]
    if options.urdf_path is not None:
        args += ["--urdf", str(options.urdf_path)]
    return args


def _raise_interrupt(*_) -> None:
    raise KeyboardInterrupt


def run_task(task: Task, robot: RobotModel, config: R1Config, options: SessionOptions,
             out: TextIO = sys.stdout) -> int:
    """Run ``task`` and write its run folder; 0 when every step passed, 1 when a step failed, 130 on Ctrl-C."""
    folder = run_folder(options.runs_dir, task.name)
    if options.config_overrides:
        merged = folder / "config.yaml"
        merged.write_text(yaml.safe_dump(merge(read_yaml(options.config_path or DEFAULT_CONFIG),
                                               options.config_overrides), sort_keys=False))
        options = replace(options, config_path=merged)
    children = Children(folder, out)
    display = ProgressDisplay(out)
    results: list[StepResult] = []
    runner: TaskRunner | None = None
    outcome, problem = "failed", ""
    started = time.monotonic()
    t0_ns = time.time_ns()
    signal.signal(signal.SIGTERM, _raise_interrupt)
    # Ctrl-C interrupts even where the parent left SIGINT ignored (a job started in the background of a script).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    out.write(f"r1-wbc: task {task.name!r} ({len(task.steps)} steps) from {task.source}; run folder {folder}\n")
    try:
        with RosRobotLink(robot, config) as link:
            if options.start_stack:
                _start_stack(link, children, options, config)
            if options.record:
                children.start("record", "record", "--output", str(folder / "recording.mcap"))
            if options.ui_args:
                children.start("ui", "ui", *_common_args(options), *options.ui_args)
            _wait_ready(link, children, options, config)
            out.write("controller ready: running the steps\n")
            t0_ns = time.time_ns()
            runner = TaskRunner(link, robot, config, progress=display)
            results = runner.run(task, before_step=children.check, finished=display.finished)
            outcome = "passed" if len(results) == len(task.steps) and all(r.passed for r in results) else "failed"
    except KeyboardInterrupt:
        outcome, problem = "interrupted", "interrupted (Ctrl-C)"
    except LinkError as exc:
        outcome, problem = "failed", str(exc)
    finally:
        if runner is not None:
            results = runner.results
        children.stop_all()
        rclpy.try_shutdown()
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    wall = time.monotonic() - started
    if problem:
        out.write(f"r1-wbc: {problem}\n")
    _write_records(task, robot, config, folder, results, outcome, wall, t0_ns, options, out)
    if outcome == "passed":
        return 0
    failed = next((r for r in results if not r.passed), None)
    if failed is not None:
        out.write(f"r1-wbc: step {failed.index} ({failed.label}) failed: {failed.message}\n")
    return 130 if outcome == "interrupted" else 1


def _start_stack(link: RosRobotLink, children: Children, options: SessionOptions, config: R1Config) -> None:
    """Start the simulated R1 and the controller, unless a driver already publishes on this ROS domain."""
    time.sleep(1.5)  # discovery
    feedback = config.topics.name("feedback_torso")
    if link.node.count_publishers(feedback):
        raise LinkError(f"a driver already publishes {feedback} on ROS_DOMAIN_ID="
                        f"{os.environ.get('ROS_DOMAIN_ID', '0')}: not starting a simulated R1 beside it "
                        "(use r1-wbc task, or another ROS_DOMAIN_ID)")
    sim_args = ["--sim-config", str(options.sim_config_path)] if options.sim_config_path else []
    children.start("sim", "sim", *_common_args(options), *sim_args)
    children.start("controller", "run", *_common_args(options))


def _wait_ready(link: RosRobotLink, children: Children, options: SessionOptions, config: R1Config) -> None:
    """Wait for the controller (and the recorder's subscriptions), failing early if a child exits."""
    deadline = time.monotonic() + options.ready_timeout
    feedback = config.topics.name("feedback_torso")
    while True:
        children.check()
        missing = link.missing()
        if options.record and not any(info.node_name == RECORDER_NODE
                                      for info in link.node.get_subscriptions_info_by_topic(feedback)):
            missing.append("the recorder's subscriptions")
        if not missing:
            return
        if time.monotonic() > deadline:
            raise LinkError(f"not ready after {options.ready_timeout:g} s: no {', '.join(missing)}")
        time.sleep(0.2)


def _write_records(task: Task, robot: RobotModel, config: R1Config, folder: Path, results: list[StepResult],
                   outcome: str, wall: float, t0_ns: int, options: SessionOptions, out: TextIO) -> None:
    """The figure, summary.json and the printed table of a finished run."""
    recording = folder / "recording.mcap"
    files = {}
    topics = {}
    loop = None
    if options.record:
        try:
            topics = census(recording)
            series = read_run(recording, robot, config, t0_ns)
            loop = loop_summary(series.loop)
            plot_run(series, folder / "figure.png", f"{task.name}: {outcome}")
            files = {"recording": str(recording), "figure": str(folder / "figure.png")}
        except RecordingError as exc:
            out.write(f"r1-wbc: no figure: {exc}\n")
    files["summary"] = str(folder / "summary.json")
    write_summary(folder / "summary.json", task.name, task.source, results, len(task.steps), wall, loop, topics,
                  files, outcome)
    out.write("\n" + summary_table(results, [s.label for s in task.steps], loop, config.control_rate_hz,
                                   options.record) + "\n")
    out.write(f"\n{outcome}: {sum(r.passed for r in results)} of {len(task.steps)} steps passed in {wall:.1f} s; "
              f"records in {folder}\n")
