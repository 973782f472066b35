"""End-to-end test harness: the simulated R1 and the controller as separate processes, watched over real ROS 2.

``Stack`` starts ``r1-wbc sim`` and ``r1-wbc run`` (each ``python -m r1_wbc.ros.cli``), and an observer node in the
test process that records every driver feedback message and every motor command the controller publishes.
Hand positions are computed from the fed-back joint positions with the model's forward kinematics.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import invariants
import numpy as np
import rclpy
import yaml
from geometry_msgs.msg import Vector3
from hdas_msg.msg import FeedbackStatus, MotorControl
from r1_wbc_msgs.msg import ControllerStatus, GroupStatus
from r1_wbc_msgs.srv import ApplyWrench, InjectError, SetFeedback
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from r1_wbc.robot.config import DEFAULT_CONFIG, SIM_HOST_CONFIG, merge, read_yaml
from r1_wbc.robot.model import GRIPPER_FRAMES, MOTOR_GROUPS, RobotModel
from r1_wbc.ros import codec
from r1_wbc.ros.runtime import not_spun, take_all
from r1_wbc.sim.config import DEFAULT_SIM_CONFIG

# The simulated driver on this shared 2-core machine stalls at times (its log: "simulation 930 ms behind real
# time"; gaps of 0.25-1.5 s under load, and messages stamped up to 0.35 s before they arrive), which the feedback
# watchdog rightly takes for a lost driver. End-to-end tests run, as `r1-wbc demo` does, with the watchdog's
# thresholds of configs/sim_host.yaml, above such stalls (tests/test_safety.py shows the configured 50 ms, 0.5 s and
# 0.3 s in closed loop with the plant, where nothing stalls).
STALL_TOLERANT = read_yaml(SIM_HOST_CONFIG)
FEEDBACK = {"torso": "/hdas/feedback_torso", "left_arm": "/hdas/feedback_arm_left",
            "right_arm": "/hdas/feedback_arm_right"}
STATUS_ALIVE = 1.0  # s: a controller whose status is older is gone
# The driver's feedback as clients subscribe to it: best-effort (it connects to a reliable or a best-effort driver),
# with a deep queue so that a test thread busy with geometry does not make the observer drop samples.
FEEDBACK_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
DRAIN_PERIOD = 0.005  # s between two takes of the observer's busy topics
COMMANDS = {"torso": "/motion_control/control_torso", "left_arm": "/motion_control/control_arm_left",
            "right_arm": "/motion_control/control_arm_right"}


class Stack:
    """Sim and controller processes plus an observer node. Use as a context manager."""

    def __init__(self, tmp_path: Path, config_overrides: dict | None = None, sim_overrides: dict | None = None,
                 sim: bool = True, controller: bool = True) -> None:
        self.tmp_path = tmp_path
        self.robot = RobotModel()
        self.config_path = self._write(DEFAULT_CONFIG, merge(STALL_TOLERANT, config_overrides or {}), "r1.yaml")
        self.sim_config_path = self._write(DEFAULT_SIM_CONFIG, sim_overrides, "sim.yaml")
        self.with_sim = sim
        self.with_controller = controller
        self.processes: dict[str, subprocess.Popen] = {}
        self.lock = threading.Lock()
        self.feedback: dict[str, list[tuple[float, np.ndarray]]] = {g: [] for g in FEEDBACK}
        self.commands: dict[str, list[tuple[float, MotorControl]]] = {g: [] for g in COMMANDS}
        self.status: dict[str, FeedbackStatus] = {}
        # (driver stamp, positions) per feedback message: the history in the robot's order, delayed messages included
        self.stamped: dict[str, list[tuple[float, np.ndarray]]] = {g: [] for g in FEEDBACK}
        # (receipt time, driver stamp, velocities) per feedback message
        self.velocity: dict[str, list[tuple[float, float, np.ndarray]]] = {g: [] for g in FEEDBACK}
        self.controller_status: ControllerStatus | None = None
        self.statuses: dict[str, ControllerStatus] = {}  # the latest of each controller, by controller_id
        self._heard: dict[str, int] = {}  # controller_id → the order it was first heard in
        self._heard_at: dict[str, float] = {}  # controller_id → when its latest status arrived (monotonic s)
        self.context = Context()

    def _write(self, default: Path, overrides: dict | None, name: str) -> Path:
        data = yaml.safe_load(default.read_text())
        path = self.tmp_path / name
        path.write_text(yaml.safe_dump(merge(data, overrides or {})))
        return path

    # --- processes --------------------------------------------------------------------------------------

    def start_process(self, name: str, *args: str) -> subprocess.Popen:
        """Start ``python -m r1_wbc.ros.cli *args`` as ``name``, logging to ``<tmp_path>/<name>.log``, with this
        run's ROS environment (tests/conftest.py: its domain, Fast DDS over loopback UDP)."""
        log = open(self.tmp_path / f"{name}.log", "a")  # a restarted process's log follows its predecessor's
        process = subprocess.Popen([sys.executable, "-m", "r1_wbc.ros.cli", *args], stdout=log,
                                   stderr=subprocess.STDOUT)
        self.processes[name] = process
        return process

    def stop_process(self, name: str) -> None:
        process = self.processes.pop(name)
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

    def kill_process(self, name: str) -> None:
        """Kill a process without warning (SIGKILL): no shutdown code of it runs."""
        process = self.processes.pop(name)
        process.kill()
        process.wait()

    def log(self, name: str) -> str:
        return (self.tmp_path / f"{name}.log").read_text()

    def __enter__(self) -> Stack:
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("e2e_observer", context=self.context)
        # The busy topics (feedback at 500 Hz, commands at 200 Hz) are drained by a thread of their own from a node
        # no executor spins: rclpy's executor costs some 100 us a message, and at 2,100 messages a second it took
        # half a core of this 2-core machine beside the simulator and the controller. Deep queues: a drain late
        # behind a busy test thread loses nothing.
        self._drained = rclpy.create_node("e2e_recorder", context=self.context)
        self._drains: list[tuple[Subscription, Callable[[object, float, dict], None]]] = []
        for group, topic in FEEDBACK.items():
            self.drain(JointState, topic, FEEDBACK_QOS, lambda m, at, _info, g=group: self._on_feedback(g, m, at))
        for group, topic in COMMANDS.items():
            self.drain(MotorControl, topic, 1000, lambda m, at, _info, g=group: self._on_command(g, m, at))
        for group in ("arm_left", "arm_right", "torso", "chassis", "gripper_left", "gripper_right"):
            self.node.create_subscription(FeedbackStatus, f"/hdas/feedback_status_{group}",
                                          lambda m, g=group: self.status.__setitem__(g, m), FEEDBACK_QOS)
        self.node.create_subscription(ControllerStatus, "/r1_wbc/status", self._on_status, 10)
        self.publishers: dict[str, object] = {}
        self._clients: dict[str, object] = {}  # service name → its client, kept (see call)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinning = True
        self._spin_thread = threading.Thread(target=self._spin, daemon=True)
        self._spin_thread.start()
        self._drain_thread = threading.Thread(target=self._drain, daemon=True)
        self._drain_thread.start()
        if self.with_sim:
            self.start_sim()
        if self.with_controller:
            self.start_process("controller", "run", "--config", str(self.config_path))
        return self

    def start_sim(self) -> None:
        self.start_process("sim", "sim", "--config", str(self.config_path), "--sim-config", str(self.sim_config_path))

    def __exit__(self, *exc) -> None:
        for name in list(self.processes):
            self.stop_process(name)
        self._spinning = False
        self._spin_thread.join(timeout=5)
        self._drain_thread.join(timeout=5)
        self.node.destroy_node()
        self._drained.destroy_node()
        self.context.try_shutdown()

    def _spin(self) -> None:
        while self._spinning and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except InvalidHandle:
                # A publisher, subscription or client the test thread destroyed while this thread was building its
                # wait set (rclpy 7.1 catches that for taking, not for adding an event handler to the wait set).
                # Uncaught, it ended this thread: every later observation of the module's stack went stale (a
                # fresh clone saw 10 tests fail behind one "cannot use Destroyable because destruction was
                # requested").
                continue

    def drain(self, msg_type, topic: str, qos: QoSProfile | int,
              handler: Callable[[object, float, dict], None]) -> None:
        """Subscribe to a busy ``topic`` through the drain thread: ``handler(msg, arrival, info)`` gets every
        message with its arrival (monotonic s) and the middleware's message info (``publication_sequence_number``:
        the publisher's count, which tells what it sent whatever this observer had time to read)."""
        self._drains.append((self._drained.create_subscription(msg_type, topic, not_spun, qos), handler))

    def _drain(self) -> None:
        """Every DRAIN_PERIOD, take every message of the drained subscriptions, each with its arrival time
        (monotonic s, from the middleware's reception stamp on the wall clock)."""
        while self._spinning and self.context.ok():
            offset = time.time() - time.monotonic()
            for subscription, handle in self._drains:
                for msg, info in take_all(subscription):
                    handle(msg, (info["received_timestamp"] * 1e-9 or time.time()) - offset, info)
            time.sleep(DRAIN_PERIOD)

    def _on_feedback(self, group: str, msg: JointState, now: float) -> None:
        with self.lock:
            self.feedback[group].append((now, np.asarray(msg.position, float)))
            self.stamped[group].append((codec.stamp_to_seconds(msg.header.stamp), np.asarray(msg.position, float)))
            self.velocity[group].append((now, codec.stamp_to_seconds(msg.header.stamp),
                                         np.asarray(msg.velocity, float)))

    def _on_status(self, msg: ControllerStatus) -> None:
        with self.lock:
            self.statuses[msg.controller_id] = msg
            self._heard.setdefault(msg.controller_id, len(self._heard))
            self._heard_at[msg.controller_id] = time.monotonic()
            # The first controller still heard from (a test may start a second one, or restart the first).
            alive = [i for i, at in self._heard_at.items() if time.monotonic() - at < STATUS_ALIVE]
            self.controller_status = self.statuses[min(alive, key=self._heard.__getitem__)]

    def publish(self, msg_type, topic: str, msg) -> None:
        """Publish ``msg`` on ``topic`` from the observer node (publishers are kept per topic)."""
        if topic not in self.publishers:
            self.publishers[topic] = self.node.create_publisher(msg_type, topic, 10)
            time.sleep(0.5)  # let the controller's subscription match before the first message
        self.publishers[topic].publish(msg)

    def group(self, name: str) -> GroupStatus:
        """The controller's latest status of group ``name`` (an empty one before the first status)."""
        with self.lock:
            status = self.controller_status
        for group in status.groups if status is not None else ():
            if group.name == name:
                return group
        return GroupStatus(name=name)

    def modes(self) -> dict[str, str]:
        return {g: self.group(g).mode for g in FEEDBACK}

    def last_rejection(self) -> str:
        """The controller's latest rejected command with its reason ("" none)."""
        with self.lock:
            status = self.controller_status
        return status.rejected[-1] if status is not None and status.rejected else ""

    def _on_command(self, group: str, msg: MotorControl, at: float) -> None:
        with self.lock:
            self.commands[group].append((at, msg))

    # --- observations -----------------------------------------------------------------------------------

    def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        logs = "\n".join(f"--- {name}\n{self.log(name)[-3000:]}" for name in ("sim", "controller")
                         if (self.tmp_path / f"{name}.log").exists())
        raise AssertionError(f"timed out after {timeout} s waiting for {what}\n{self._observations()}\n{logs}")

    def status_after(self, after: float, timeout: float = 5.0) -> ControllerStatus:
        """The controller's status, once one has been heard after ``after`` (s, ``time.monotonic``)."""

        def fresh() -> bool:
            with self.lock:
                return bool(self._heard_at) and max(self._heard_at.values()) > after

        self.wait_until(fresh, timeout, "a status newer than the time asked for")
        with self.lock:
            return self.controller_status

    def _observations(self) -> str:
        """What the observer saw last, for a post-mortem: feedback and status ages, the controller's modes, and
        how many subscribers each of the observer's publishers is matched with."""
        now = time.monotonic()
        with self.lock:
            feedback = {g: f"{now - samples[-1][0]:.2f} s" if samples else "none"
                        for g, samples in self.feedback.items()}
            status = {i: f"{now - at:.2f} s" for i, at in self._heard_at.items()}
        matched = {topic: publisher.get_subscription_count() for topic, publisher in self.publishers.items()}
        threads = ", ".join(f"{name} thread {'alive' if thread.is_alive() else 'DEAD'}"
                            for name, thread in (("spin", self._spin_thread), ("drain", self._drain_thread)))
        return (f"--- observer ({threads}): latest feedback "
                f"{feedback} ago; statuses {status} ago; modes {self.modes()}; "
                f"live processes {[n for n, p in self.processes.items() if p.poll() is None]}; "
                f"subscribers matched per published topic {matched}")

    def wait_for_commands(self, timeout: float = 30.0) -> None:
        self.wait_until(lambda: all(self.commands[g] for g in COMMANDS) and all(self.feedback[g] for g in FEEDBACK),
                        timeout, "the controller's first commands and the driver's feedback")

    def positions(self, group: str) -> np.ndarray:
        """Latest fed-back positions of a motor group (driver order; arms without the gripper entry)."""
        with self.lock:
            position = self.feedback[group][-1][1]
        return position[:6] if group != "torso" else position

    def configuration(self) -> np.ndarray:
        return self.robot.configuration({g: self.positions(g) for g in FEEDBACK})

    def hand_position(self, arm: str) -> np.ndarray:
        """Position (m, base_link) of the arm's gripper link from the latest feedback."""
        return self.robot.frame_pose(self.configuration(), GRIPPER_FRAMES[arm]).translation.copy()

    def ticks(self, since: float) -> list[dict[str, MotorControl]]:
        """The controller's motor commands received since ``since`` (monotonic s), one dict per control tick with
        a command of every group: the commands of one tick share their header stamp. (Pairing by position in the
        lists would not do: each topic's subscription matches, and may drop, on its own.)"""
        by_stamp: dict[tuple[int, int], dict[str, MotorControl]] = {}
        with self.lock:
            for group in COMMANDS:
                for at, msg in self.commands[group]:
                    if at >= since:
                        by_stamp.setdefault((msg.header.stamp.sec, msg.header.stamp.nanosec), {})[group] = msg
        return [tick for _stamp, tick in sorted(by_stamp.items()) if len(tick) == len(COMMANDS)]

    def command_arrays(self, group: str, key: str) -> np.ndarray:
        with self.lock:
            return np.array([list(getattr(msg, key)) for _t, msg in self.commands[group]])

    def call(self, srv_type, name: str, request, timeout: float = 10.0):
        """Call service ``name`` and return its response. Clients are kept per service: a client made for one call
        can send its request before the server's reply writer has matched it (``wait_for_service`` sees only the
        server), and the reply is lost; on a loaded machine that hung a soak's fault injection twice."""
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f"service {name} not available")
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        if not future.done():
            raise AssertionError(f"service {name} did not answer in {timeout} s")
        return future.result()

    def push(self, link: str, force: tuple[float, float, float], duration: float) -> None:
        request = ApplyWrench.Request(link=link, force=Vector3(x=force[0], y=force[1], z=force[2]),
                                      duration=duration)
        response = self.call(ApplyWrench, "/sim/apply_wrench", request)
        assert response.success, response.message


    # --- the simulated R1's test API and the controller's safety services -----------------------------------

    def set_feedback(self, topic: str, enabled: bool = True, delay: float = 0.0) -> None:
        response = self.call(SetFeedback, "/sim/set_feedback", SetFeedback.Request(topic=topic, enabled=enabled,
                                                                                    delay=delay))
        assert response.success, response.message

    def inject_error(self, group: str, joint: str, code: int) -> None:
        response = self.call(InjectError, "/sim/inject_error", InjectError.Request(group=group, joint=joint,
                                                                                    error_code=code))
        assert response.success, response.message

    def trigger(self, name: str) -> Trigger.Response:
        return self.call(Trigger, name, Trigger.Request())

    def estop(self) -> str:
        """The controller's engaged emergency stop ("" released, or no status yet)."""
        with self.lock:
            return self.controller_status.estop if self.controller_status is not None else ""

    def hand_track(self, arm: str, since_stamp: float) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (s) and positions (m, base_link) of the arm's gripper link over the fed-back history stamped after
        ``since_stamp``, in stamp order (delayed messages included), each with the torso sample nearest in stamp
        (a torso that moves moves the hand too)."""
        with self.lock:
            # By stamp alone: two samples may share a stamp (a driver that publishes one state twice, as the
            # simulator did after a stall), and their position arrays do not compare.
            arm_history = sorted((s for s in self.stamped[arm] if s[0] > since_stamp), key=lambda s: s[0])
            torso = sorted((s for s in self.stamped["torso"] if s[0] > since_stamp - 0.1), key=lambda s: s[0])
        torso_stamps = np.array([t for t, _p in torso])
        other = "right_arm" if arm == "left_arm" else "left_arm"
        positions = []
        for stamp, position in arm_history:
            nearest = torso[int(np.argmin(np.abs(torso_stamps - stamp)))][1]
            q = self.robot.configuration({"torso": nearest, arm: position[:6], other: self.positions(other)})
            positions.append(self.robot.frame_pose(q, GRIPPER_FRAMES[arm]).translation)
        return np.array([t for t, _p in arm_history]), np.array(positions).reshape(-1, 3)

    def hand_heights(self, arm: str, since_stamp: float) -> np.ndarray:
        """Heights (m, base_link) of the arm's gripper link after ``since_stamp`` (:meth:`hand_track`)."""
        return self.hand_track(arm, since_stamp)[1][:, 2]


def assert_commands_within_limits(stack: Stack, config) -> None:
    """Every published motor command is finite and its t_ff inside the configured torque limits."""
    for group in COMMANDS:
        limit = np.asarray(config.group(group).torque)
        for key in ("p_des", "v_des", "kp", "kd", "t_ff"):
            values = stack.command_arrays(group, key)
            assert values.size and np.all(np.isfinite(values)), f"{group}.{key}: non-finite value published"
        t_ff = stack.command_arrays(group, "t_ff")
        worst = np.max(np.abs(t_ff) - limit)
        assert worst <= 1e-4, f"{group}: t_ff exceeded its torque limit by {worst} Nm"


CLOCK_JITTER = 2e-5  # s: a command's stamp is read off the ROS clock microseconds after the loop's own clock
RESTART_GAP = 0.5  # s between two commands: a controller restarted (its first command starts at the measured pose)


def assert_invariants(stack: Stack) -> None:
    """Every command our controller published satisfies the invariants (:mod:`invariants`: the limits read from
    configs/r1.yaml and the URDF, not from the guard's objects), each |Δp_des| within v_max
    times the time between the commands' stamps (taken at the start of each tick; gaps from messages the observer
    missed or from yielding allow their motion). After a gap of :data:`RESTART_GAP` (a restarted controller, or one
    back from yielding) the motion is checked from the first command on: it starts at the measured pose, which may lie
    just outside the range it returns into."""
    for group in MOTOR_GROUPS:
        limits = invariants.load_limits()[group]
        with stack.lock:
            messages = [msg for _t, msg in stack.commands[group] if msg.name == group]
        previous, previous_stamp = None, None
        for msg in messages:
            command = {key: np.array(list(getattr(msg, key)), float) for key in invariants.FIELDS}
            stamp = stamp_seconds(msg)
            if previous_stamp is not None and stamp - previous_stamp > RESTART_GAP:
                # A restart or a return from yielding: the guard restarts at the measured pose, where the first
                # command starts (the restart test checks that), which may lie just outside the range.
                previous, previous_stamp = command["p_des"], None
            period = 0.0 if previous_stamp is None else (stamp - previous_stamp) * 1.0001 + CLOCK_JITTER
            problems = invariants.violations(limits, command, previous, period)
            assert not problems, f"{group} at {stamp:.3f}: {problems}"
            previous, previous_stamp = command["p_des"], stamp


def stamp_seconds(msg) -> float:
    return codec.stamp_to_seconds(msg.header.stamp)
