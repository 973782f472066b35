"""Loop timing of the controller against a bare sleep loop on the same machine, under the same driver traffic.

Run: ``.venv/bin/python bench/loop.py [--rates 200 500 1000] [--duration 20]``. Prints one table: for each control
rate, the bare loop, the rclpy floor, the controller, and the stand-in driver during the bare loop and the
controller; per line the ticks measured, the achieved rate ``(ticks - 1) / span`` (Hz), the share of late ticks (gap
to the previous tick > 1.5 periods, %), the p99 and max gap (ms), the process's CPU share of one core (%), and for
the floor and the controller the ratios to the bare loop of the late share and of the achieved rate. The header
gives the machine-wide load average at the start.

How: a stand-in driver (a child process, plain rclpy, no executor) publishes every driver feedback topic the
controller subscribes to at ``--driver-rate`` (default 500 Hz; the six ``feedback_status_*`` at ``--status-rate``,
default 10 Hz) from one absolute-deadline sleep loop, each topic's message object reused with only the stamp
(system time) rewritten; positions are the raised ready pose. For each rate, one after the other under that load:

- the bare loop: a child process running an absolute-deadline ``time.sleep`` loop at the rate (``next += T``; more
  than a period behind, it skips to the next grid point instead of catching up), its tick start times measured;
- the rclpy floor: a child with the controller's ROS traffic in plain rclpy and no control at all (on an
  absolute-deadline thread, each tick takes the newest serialized message of the same feedback subscriptions from a
  node no executor spins, and makes the four motor commands and two gripper strokes, ``/joint_states`` at 100 Hz and
  a 33-transform ``/tf`` at 50 Hz; an EventsExecutor spins the rest), timed like the bare loop: what the traffic
  alone costs in Python, the floor under the controller's CPU share;
- the controller: ``r1-wbc run --config <configs/r1.yaml with control_rate_hz set>``, its ticks measured from the
  outside as the header stamps of its ``/motion_control/control_torso`` commands (one per tick), received here
  (rclpy EventsExecutor, serialized messages: only the stamp is read).

Each is given ``--warmup`` seconds (default 2; the controller's counted from its first command), then measured for
``--duration`` seconds; CPU shares are ``psutil`` user + system time over that window divided by its wall time.
The driver's achieved rate comes from its own cycle start times in the same windows (one publish per topic per
cycle). The machine is shared: compare the controller only with the bare loop of the same run.
The script runs on its own DDS domain (``--domain-id``, random in 151..199 by default) with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Every child is stopped with SIGINT, then killed after a timeout, on
every exit path (children also get SIGTERM from the kernel if this process dies).
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import random
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO_ROOT / "configs" / "r1.yaml"
TORSO_COMMAND_TOPIC = "/motion_control/control_torso"
LATE_FACTOR = 1.5       # a gap longer than this many periods is a late tick
STOP_TIMEOUT = 10.0     # s between SIGINT and SIGKILL for a child
PR_SET_DEATHSIG = 1

# The stand-in driver's pose: the raised ready pose, inside the joint limits (rad); grippers at 50 mm.
TORSO_POSE = [0.7494, -1.5035, -1.1, 0.0]
LEFT_ARM_POSE = [1.56, 2.94, -2.54, 0.0, 0.0, 0.0, 0.0]    # J1..J6, gripper joint
RIGHT_ARM_POSE = [-1.56, 2.94, -2.54, 0.0, 0.0, 0.0, 0.0]
STROKE_MM = 50.0
STATUS_GROUPS = ("arm_left", "arm_right", "torso", "chassis", "gripper_left", "gripper_right")


# --- the children: an absolute-deadline loop, bare or publishing the driver's feedback ---------------------------

def deadline_loop(rate_hz: float, tick: Callable[[int], None], stopped: Callable[[], bool]) -> array:
    """Call ``tick(k)`` at ``rate_hz`` on an absolute-deadline grid until ``stopped()``; returns the tick start
    times (``time.monotonic()``, s). More than one period behind, the loop skips to the next grid point."""
    period = 1.0 / rate_hz
    starts = array("d")
    next_tick = time.monotonic()
    k = 0
    while not stopped():
        starts.append(time.monotonic())
        tick(k)
        k += 1
        next_tick += period
        now = time.monotonic()
        if now - next_tick > period:
            next_tick += math.ceil((now - next_tick) / period) * period
        time.sleep(max(0.0, next_tick - now))
    return starts


def _stop_flag() -> Callable[[], bool]:
    """A flag that SIGINT and SIGTERM set (the loop ends within a period)."""
    stop: list[bool] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    return lambda: bool(stop)


def run_bare(rate_hz: float, output: Path) -> int:
    """The bare loop child: ticks that do nothing; writes its tick start times (float64, s) to ``output``."""
    stopped = _stop_flag()
    starts = deadline_loop(rate_hz, lambda _k: None, stopped)
    with open(output, "wb") as f:
        starts.tofile(f)
    return 0


def run_driver(rate_hz: float, status_rate_hz: float, output: Path) -> int:
    """The stand-in driver child: every feedback topic at ``rate_hz``, the status topics at ``status_rate_hz``.
    Prints ``ready`` once its publishers exist; on SIGINT writes its cycle start times (float64, s) to ``output``."""
    stopped = _stop_flag()
    import rclpy
    from hdas_msg.msg import FeedbackStatus
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("standin_hdas")
    header = Header()  # one header shared by every message: a cycle rewrites its stamp once for all topics

    def joint_state(position: Sequence[float], velocity: Sequence[float], effort: Sequence[float]) -> JointState:
        msg = JointState(position=list(position), velocity=list(velocity), effort=list(effort))
        msg.header = header
        return msg

    feedback = {
        "/hdas/feedback_arm_left": joint_state(LEFT_ARM_POSE, [0.0] * 7, [0.0] * 7),
        "/hdas/feedback_arm_right": joint_state(RIGHT_ARM_POSE, [0.0] * 7, [0.0] * 7),
        "/hdas/feedback_torso": joint_state(TORSO_POSE, [0.0] * 4, [0.0] * 4),
        "/hdas/feedback_chassis": joint_state([0.0] * 3, [0.0] * 6, [0.0] * 6),
        "/hdas/feedback_gripper_left": joint_state([STROKE_MM], [], []),
        "/hdas/feedback_gripper_right": joint_state([STROKE_MM], [], []),
    }
    status = {}
    for group in STATUS_GROUPS:
        msg = FeedbackStatus(name_id=group, errors=[])
        msg.header = header
        status[f"/hdas/feedback_status_{group}"] = msg
    feedback_pubs = [(node.create_publisher(JointState, topic, 10), msg) for topic, msg in feedback.items()]
    status_pubs = [(node.create_publisher(FeedbackStatus, topic, 10), msg) for topic, msg in status.items()]
    status_every = max(1, round(rate_hz / status_rate_hz))
    stamp = header.stamp

    def tick(k: int) -> None:
        stamp.sec, stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        for publisher, msg in feedback_pubs:
            publisher.publish(msg)
        if k % status_every == 0:
            for publisher, msg in status_pubs:
                publisher.publish(msg)

    print("ready", flush=True)
    try:
        starts = deadline_loop(rate_hz, tick, stopped)
        with open(output, "wb") as f:
            starts.tofile(f)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_floor(rate_hz: float, output: Path) -> int:
    """The rclpy floor child: the controller's ROS traffic and nothing else. In a thread at ``rate_hz`` on an
    absolute-deadline grid, each tick takes the newest serialized message of the driver's feedback and status topics
    as the controller does (subscriptions of depth 1 on a node no executor spins, ``r1_wbc.ros.runtime.take_all``),
    then makes the controller's publishes (four ``MotorControl``, two gripper strokes), and ``/joint_states`` every
    other tick at 200 Hz (at most 100 Hz) with ``/tf`` at half that, each message object reused with only its stamp
    rewritten. An EventsExecutor spins the publishing node with ``spin_once`` in the main thread, as the
    controller's spins its own. On SIGINT writes its tick start times (float64, s) to ``output``."""
    stopped = _stop_flag()
    import rclpy
    from geometry_msgs.msg import TransformStamped
    from hdas_msg.msg import FeedbackStatus, MotorControl
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float32, Header
    from tf2_msgs.msg import TFMessage

    from r1_wbc.ros.runtime import not_spun, take_all

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("floor_controller")
    feedback_node = rclpy.create_node("floor_controller_feedback")
    feedback = [feedback_node.create_subscription(JointState, f"/hdas/feedback_{topic}", not_spun, 1, raw=True)
                for topic in ("arm_left", "arm_right", "torso", "chassis", "gripper_left", "gripper_right")]
    feedback += [feedback_node.create_subscription(FeedbackStatus, f"/hdas/feedback_status_{group}", not_spun, 1,
                                                   raw=True) for group in STATUS_GROUPS]
    kept: dict[int, bytes] = {}
    header = Header()
    motors = []
    for topic, joints in (("control_torso", 4), ("control_arm_left", 6), ("control_arm_right", 6),
                          ("control_chassis", 3)):
        zeros = [0.0] * joints
        msg = MotorControl(p_des=zeros, v_des=zeros, kp=zeros, kd=zeros, t_ff=zeros)
        msg.header = header
        motors.append((node.create_publisher(MotorControl, f"/motion_control/{topic}", 10), msg))
    strokes = [(node.create_publisher(Float32, f"/motion_control/position_control_gripper_{side}", 10),
                Float32(data=STROKE_MM)) for side in ("left", "right")]
    joint_state = JointState(name=[f"joint{i}" for i in range(32)], position=[0.0] * 32, velocity=[0.0] * 32,
                             effort=[0.0] * 32)
    joint_state.header = header
    # every message holds the one header object: a tick rewrites its stamp once for all of them
    transforms = TFMessage(transforms=[TransformStamped(header=header, child_frame_id=f"link{i}") for i in range(33)])
    joint_state_pub = node.create_publisher(JointState, "/floor/joint_states", 10)
    tf_pub = node.create_publisher(TFMessage, "/floor/tf", 10)
    every = max(1, round(rate_hz / 100.0))
    stamp = header.stamp

    def tick(k: int) -> None:
        for index, subscription in enumerate(feedback):
            for data, _info in take_all(subscription):
                kept[index] = data
        stamp.sec, stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        for publisher, msg in motors:
            publisher.publish(msg)
        for publisher, msg in strokes:
            publisher.publish(msg)
        if k % every == 0:
            joint_state_pub.publish(joint_state)
            if k % (2 * every) == 0:
                tf_pub.publish(transforms)

    starts = array("d")
    loop = threading.Thread(target=lambda: starts.extend(deadline_loop(rate_hz, tick, stopped)))
    loop.start()
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while not stopped():
            executor.spin_once(timeout_sec=0.1)
    finally:
        loop.join()
        with open(output, "wb") as f:
            starts.tofile(f)
        feedback_node.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- the bench process ------------------------------------------------------------------------------------------

_libc = ctypes.CDLL(None, use_errno=True)


def _die_with_parent() -> None:
    """In a child before exec: the kernel sends it SIGTERM when this process dies (no orphans, even on SIGKILL)."""
    _libc.prctl(PR_SET_DEATHSIG, signal.SIGTERM)


class Children:
    """The child processes started by the bench; ``stop_all`` stops every one still running."""

    def __init__(self) -> None:
        self.processes: list[subprocess.Popen] = []

    def start(self, args: Sequence[str], **kwargs) -> subprocess.Popen:
        process = subprocess.Popen(list(args), cwd=REPO_ROOT, preexec_fn=_die_with_parent, **kwargs)
        self.processes.append(process)
        return process

    @staticmethod
    def stop(process: subprocess.Popen, timeout: float = STOP_TIMEOUT) -> int:
        """SIGINT, then SIGKILL if it is still running after ``timeout`` seconds; returns its exit status."""
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout)
            except subprocess.TimeoutExpired:
                process.kill()
        return process.wait()

    def stop_all(self) -> None:
        for process in reversed(self.processes):
            self.stop(process)


class CommandTicks:
    """Header stamps (s, the controller's clock: system time) of the torso commands received, serialized messages
    taken by an EventsExecutor in its own thread (``spin_once`` in a loop)."""

    def __init__(self) -> None:
        import rclpy
        from hdas_msg.msg import MotorControl
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.stamps: list[float] = []
        self.node = rclpy.create_node("bench_loop")
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(MotorControl, TORSO_COMMAND_TOPIC, self._on_command, qos, raw=True)
        self.executor = EventsExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_command(self, data: bytes) -> None:
        # CDR: 4-byte encapsulation header (byte 1: 1 little-endian, 0 big-endian), then the Header's int32 sec and
        # uint32 nanosec.
        order = "little" if data[1] == 1 else "big"
        sec = int.from_bytes(data[4:8], order, signed=True)
        self.stamps.append(sec + int.from_bytes(data[8:12], order) * 1e-9)

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.1)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.node.destroy_node()


@dataclass
class Window:
    """A measurement window: its bounds on both clocks (s) and the CPU time (s) of the measured processes in it."""
    monotonic: tuple[float, float]
    wall: tuple[float, float]
    cpu: dict[int, float]

    @property
    def seconds(self) -> float:
        return self.monotonic[1] - self.monotonic[0]


def cpu_seconds(pid: int) -> float:
    import psutil

    times = psutil.Process(pid).cpu_times()
    return times.user + times.system


def measure(duration: float, pids: Sequence[int]) -> Window:
    """Sleep ``duration`` seconds; the window's bounds and each process's CPU time over it."""
    start_cpu = {pid: cpu_seconds(pid) for pid in pids}
    start = (time.monotonic(), time.time())
    time.sleep(duration)
    end = (time.monotonic(), time.time())
    cpu = {pid: cpu_seconds(pid) - start_cpu[pid] for pid in pids}
    return Window((start[0], end[0]), (start[1], end[1]), cpu)


@dataclass
class Figures:
    """Timing of one loop over one window."""
    ticks: int
    rate_hz: float       # (ticks - 1) / span
    late: float          # share of gaps > LATE_FACTOR periods
    p99_gap_ms: float
    max_gap_ms: float
    cpu: float           # share of one core

    @classmethod
    def of(cls, times: "np.ndarray", bounds: tuple[float, float], period: float, cpu: float) -> "Figures":
        import numpy as np

        times = np.sort(times[(times >= bounds[0]) & (times <= bounds[1])])
        if times.size < 2:
            return cls(int(times.size), float("nan"), float("nan"), float("nan"), float("nan"), cpu)
        gaps = np.diff(times)
        return cls(int(times.size), (times.size - 1) / (times[-1] - times[0]),
                   float(np.mean(gaps > LATE_FACTOR * period)), float(np.percentile(gaps, 99)) * 1e3,
                   float(gaps.max()) * 1e3, cpu)


def _ratio(value: float, reference: float) -> str:
    if reference == 0.0:
        return "-" if value == 0.0 else "inf"
    return f"{value / reference:.2f}"


def start_driver(children: Children, args: argparse.Namespace, output: Path, timeout: float) -> subprocess.Popen:
    process = children.start([sys.executable, __file__, "_driver", "--rate", str(args.driver_rate),
                              "--status-rate", str(args.status_rate), "--output", str(output)],
                             stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([process.stdout], [], [], timeout)
    if not ready or process.stdout.readline().strip() != "ready":
        raise RuntimeError(f"the stand-in driver did not start within {timeout:g} s (exit status {process.poll()})")
    return process


def run_child_window(children: Children, kind: str, rate: float, args: argparse.Namespace, tmp: Path,
                     driver_pid: int) -> tuple[Figures, Window]:
    """One window of a child loop that times itself: ``_bare`` or ``_floor``."""
    import numpy as np

    output = tmp / f"{kind}_{rate:g}.f64"
    process = children.start([sys.executable, __file__, kind, "--rate", str(rate), "--output", str(output)])
    time.sleep(args.warmup)
    if process.poll() is not None:
        raise RuntimeError(f"the {kind[1:]} loop exited early (status {process.returncode})")
    window = measure(args.duration, [process.pid, driver_pid])
    if Children.stop(process) != 0 or not output.exists():
        raise RuntimeError(f"the {kind[1:]} loop failed (exit status {process.returncode})")
    starts = np.fromfile(output, dtype=np.float64)
    return Figures.of(starts, window.monotonic, 1.0 / rate, window.cpu[process.pid] / window.seconds), window


def run_controller_window(children: Children, ticks: CommandTicks, rate: float, args: argparse.Namespace,
                          tmp: Path, driver_pid: int) -> tuple[Figures, Window]:
    import numpy as np
    import yaml

    config = yaml.safe_load(args.config.read_text())
    config["control_rate_hz"] = int(rate) if float(rate).is_integer() else rate
    config_path = tmp / f"r1_{rate:g}.yaml"
    config_path.write_text(yaml.safe_dump(config, sort_keys=False))
    script = Path(sys.executable).with_name("r1-wbc")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "r1_wbc.ros.cli"]
    log_path = tmp / f"controller_{rate:g}.log"
    ticks.stamps.clear()
    with open(log_path, "w") as log:
        process = children.start([*command, "run", "--config", str(config_path)], stdout=log,
                                 stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + args.start_timeout
        while not ticks.stamps:
            if process.poll() is not None or time.monotonic() > deadline:
                what = (f"exited with status {process.returncode}" if process.returncode is not None
                        else f"sent no command within {args.start_timeout:g} s")
                tail = "\n".join(log_path.read_text().splitlines()[-20:])
                raise RuntimeError(f"the controller at {rate:g} Hz {what}; its log ends:\n{tail}")
            time.sleep(0.05)
        time.sleep(args.warmup)
        window = measure(args.duration, [process.pid, driver_pid])
        time.sleep(0.2)  # commands of the window's last ticks still in flight
        stamps = np.array(ticks.stamps)
    finally:
        Children.stop(process)
    return Figures.of(stamps, window.wall, 1.0 / rate, window.cpu[process.pid] / window.seconds), window


def print_table(args: argparse.Namespace, load: tuple[float, float, float], domain: int,
                rows: list[tuple[float, str, Figures, str, str]]) -> None:
    print(f"loop timing (bench/loop.py): {args.duration:g} s per window after {args.warmup:g} s warm-up; "
          f"stand-in driver {args.driver_rate:g} Hz x 6 feedback topics, status {args.status_rate:g} Hz x 6; "
          f"late = gap > {LATE_FACTOR:g} periods")
    print(f"machine: {os.cpu_count()} CPUs, load average at start {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
          f"(1/5/15 min); ROS_DOMAIN_ID {domain}")
    print(f"{'rate_Hz':>7}  {'loop':<12} {'ticks':>6} {'achieved_Hz':>11} {'late_%':>7} {'p99_ms':>7} "
          f"{'max_ms':>7} {'cpu_%':>6} {'late_x':>7} {'rate_x':>7}")
    for rate, name, f, late_ratio, rate_ratio in rows:
        print(f"{rate:>7g}  {name:<12} {f.ticks:>6d} {f.rate_hz:>11.1f} {f.late * 100:>7.2f} {f.p99_gap_ms:>7.2f} "
              f"{f.max_gap_ms:>7.1f} {f.cpu * 100:>6.1f} {late_ratio:>7} {rate_ratio:>7}")
    print("late_x, rate_x: controller (or rclpy floor) / bare loop of the same rate. rclpy floor: the controller's "
          "subscriptions and per-tick publishes in plain rclpy, no control (what its ROS traffic alone costs). "
          "driver(bare), driver(ctrl): the stand-in driver's own cycles during the bare loop's and the controller's "
          "window (period 1/driver rate).")


def bench(args: argparse.Namespace) -> int:
    import numpy as np
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    domain = args.domain_id if args.domain_id is not None else random.randint(151, 199)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM unwinds like Ctrl-C: children stopped
    load = os.getloadavg()
    children = Children()
    results: list[tuple[float, Figures, Figures, Figures, Window, Window]] = []
    with tempfile.TemporaryDirectory(prefix="bench_loop_") as tmp_name:
        tmp = Path(tmp_name)
        driver_times = tmp / "driver.f64"
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        ticks = None
        try:
            driver = start_driver(children, args, driver_times, args.start_timeout)
            ticks = CommandTicks()
            for rate in args.rates:
                bare, bare_window = run_child_window(children, "_bare", rate, args, tmp, driver.pid)
                floor, _floor_window = run_child_window(children, "_floor", rate, args, tmp, driver.pid)
                controller, controller_window = run_controller_window(children, ticks, rate, args, tmp, driver.pid)
                results.append((rate, bare, floor, controller, bare_window, controller_window))
            if Children.stop(driver) != 0 or not driver_times.exists():
                raise RuntimeError(f"the stand-in driver failed (exit status {driver.returncode})")
        finally:
            children.stop_all()
            if ticks is not None:
                ticks.close()
            rclpy.try_shutdown()
        cycles = np.fromfile(driver_times, dtype=np.float64)
    driver_period = 1.0 / args.driver_rate
    rows: list[tuple[float, str, Figures, str, str]] = []
    for rate, bare, floor, controller, bare_window, controller_window in results:
        rows.append((rate, "bare", bare, "", ""))
        rows.append((rate, "rclpy floor", floor, _ratio(floor.late, bare.late), _ratio(floor.rate_hz, bare.rate_hz)))
        rows.append((rate, "controller", controller, _ratio(controller.late, bare.late),
                     _ratio(controller.rate_hz, bare.rate_hz)))
        for name, window in (("driver(bare)", bare_window), ("driver(ctrl)", controller_window)):
            rows.append((rate, name, Figures.of(cycles, window.monotonic, driver_period,
                                                window.cpu[driver.pid] / window.seconds), "", ""))
    print_table(args, load, domain, rows)
    return 0


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] in ("_bare", "_floor", "_driver"):  # the children (started by the bench)
        child = argparse.ArgumentParser(prog=f"loop.py {sys.argv[1]}")
        child.add_argument("--rate", type=float, required=True, help="Hz")
        child.add_argument("--status-rate", type=float, default=10.0, help="Hz (driver)")
        child.add_argument("--output", type=Path, required=True, help="where the tick start times go")
        args = child.parse_args(sys.argv[2:])
        if sys.argv[1] == "_bare":
            return run_bare(args.rate, args.output)
        if sys.argv[1] == "_floor":
            return run_floor(args.rate, args.output)
        return run_driver(args.rate, args.status_rate, args.output)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0],
                        help="control rates to measure, Hz (default: 200 500 1000)")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds measured per window (default 20)")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds skipped before each window (default 2)")
    parser.add_argument("--driver-rate", type=float, default=500.0,
                        help="stand-in driver feedback rate per topic, Hz (default 500)")
    parser.add_argument("--status-rate", type=float, default=10.0,
                        help="stand-in driver status rate per topic, Hz (default 10)")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                        help="controller config whose control_rate_hz is replaced (default: configs/r1.yaml)")
    parser.add_argument("--start-timeout", type=float, default=120.0,
                        help="seconds a child may take to start (controller: to its first command; default 120)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random in 151..199)")
    args = parser.parse_args()
    try:
        return bench(args)
    except KeyboardInterrupt:
        return 130
    except RuntimeError as exc:
        print(f"bench/loop.py: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
