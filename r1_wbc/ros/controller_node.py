"""The controller on ROS 2: ``r1-wbc run``.

A thin adapter around :class:`r1_wbc.safety.tick.SupervisedTick`. Two threads:

- the **executor** (rclpy's ``EventsExecutor``, driven by ``r1_wbc.ros.runtime.spin_node``) runs the callbacks, and
  they only *store*: validated user commands in a queue;
- the **control loop** (:class:`r1_wbc.control.loop.DeadlineLoop`) ticks at absolute deadlines of
  ``1/control_rate_hz``: it takes the newest driver feedback message of each topic (their subscriptions are on a node
  of their own, ``r1_wbc_feedback``, that no executor spins, each keeping one message: the driver's some 3,000
  messages a second are never delivered one by one, only the newest is read per tick), applies the queued commands,
  runs the supervised tick for the real elapsed period and publishes the motor commands, then the rate-limited
  outputs (gripper strokes, hand poses, odometry, status, diagnostics).

Services (free-drive, e-stop, reset) queue their request and wait for the tick that applies it, so their answer is
the controller's own. Another controller is found on the ROS graph: a publisher on one of our motor topics that is
not this node (checked every ``publish.graph_check_period``), not by reading our own commands back. This node has a
motor publisher only for the groups it commands, created when nobody else publishes on the topic and destroyed when
it yields: of two r1_wbc controllers, the one started second yields and the first never sees it.

Topics (names in ``configs/r1.yaml``; the vendor's by default): driver feedback ``/hdas/feedback_*`` and the chassis
IMU ``/hdas/imu_chassis`` (gravity's direction for the feedforward, with ``tilt.source: imu_chassis``) in, motor
commands ``/motion_control/control_{arm_left,arm_right,torso,chassis}`` and ``position_control_gripper_*`` out. User
side: hand pose targets (``/motion_target/target_pose_arm_*``, PoseStamped), joint targets
(``/motion_target/target_joint_state_*``, JointState), gripper strokes (``/r1_wbc/target_gripper_*``, Float32 mm),
base twists (``/motion_target/target_speed_chassis`` and ``/cmd_vel``, Twist), ``/motion_target/chassis_acc_limit``,
``/motion_target/brake_mode``, ``/controller`` (mode 2: the remote drives the chassis, by default through our
chassis path from its sticks), ``/hdas/bms`` (the battery: warnings, and a stop at a critical charge), the e-stop
(``/r1_wbc/emergency_stop``, Bool). Out: measured hand poses (``/motion_control/pose_ee_arm_*``, frame
``torso_link4``), ``/odom``, ``/r1_wbc/status`` (r1_wbc_msgs/ControllerStatus) and ``/diagnostics``. Services:
``/r1_wbc/free_drive_{left,right}``, ``/r1_wbc/hold_in_world_{left,right}`` and ``/r1_wbc/base_follows_hands``
(SetBool), ``/r1_wbc/estop`` and ``/r1_wbc/reset`` (Trigger),
``/r1_wbc/plan_hands`` (r1_wbc_msgs/PlanHands, on a node and executor thread of its own). Parameters
``payload_{left,right}_mass`` (kg) and ``payload_{left,right}_com`` (m, gripper frame) change the hand payloads live.
Rejected commands are logged with their reason, reported in the status, and change nothing. With
``planning.one_shot_targets`` and a planner running, one-shot hand targets go through it, as plan_hands requests
always do (:mod:`r1_wbc.ros.plan_link`).
"""

from __future__ import annotations

import gc
import math
import os
import socket
import sys
import time
from collections import deque
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from hdas_msg.msg import Bms, ControllerSignalStamped, FeedbackStatus, MotorControl
from nav_msgs.msg import Odometry
from r1_wbc_msgs.msg import ControllerStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Bool, Float32
from std_srvs.srv import SetBool, Trigger

from r1_wbc.control.commands import (BaseAccelerationLimits, BaseBrake, BaseFollowsHands, BaseTwist, Command,
                                     CommandError, EmergencyStop, FreeDrive, HoldInWorld, PayloadChange, PlannedMove,
                                     RemoteSignal, Retune, SafetyReset, StrokeTarget, TorsoTwist, check_age,
                                     joint_target, pose_request)
from r1_wbc.control.directives import RUN, Action
from r1_wbc.control.dynamics import Payload
from r1_wbc.control.events import Event, Level
from r1_wbc.control.loop import DeadlineLoop
from r1_wbc.control.state import BatteryReading, ImuReading, RobotState
from r1_wbc.robot.config import STICK_AXES, R1Config
from r1_wbc.robot.model import ARMS, BASE_FRAME, GRIPPER_FRAMES, ODOM_FRAME, TORSO_FRAME, RobotModel
from r1_wbc.ros import codec
from r1_wbc.ros.parameters import ConfigParameters
from r1_wbc.ros.plan_link import PlanHandsServer, PlannerLink
from r1_wbc.ros.robot_state import RobotStatePublisher
from r1_wbc.ros.runtime import not_spun, take_all
from r1_wbc.ros.status import NodeReport, controller_status, diagnostics
from r1_wbc.safety.supervisor import CHASSIS
from r1_wbc.safety.tick import Outcome, SupervisedTick

SIDES = {"left": "left_arm", "right": "right_arm"}
# Driver feedback topics (config keys) → our groups; arms, torso and grippers keep only their latest message.
JOINT_FEEDBACK = {"feedback_arm_left": "left_arm", "feedback_arm_right": "right_arm", "feedback_torso": "torso"}
IMU_KEY = "imu_chassis"  # the IMU whose orientation gives the feedforward its gravity direction (tilt.source)
GRIPPER_FEEDBACK = {"feedback_gripper_left": "left_gripper", "feedback_gripper_right": "right_gripper"}
# Driver status topics (feedback_status_<key>) → our groups.
STATUS_GROUPS = {"arm_left": "left_arm", "arm_right": "right_arm", "torso": "torso", "chassis": "chassis",
                 "gripper_left": "left_gripper", "gripper_right": "right_gripper"}
MOTOR_TOPICS = {"left_arm": "control_arm_left", "right_arm": "control_arm_right", "torso": "control_torso",
                CHASSIS: "control_chassis"}
GRIPPER_COMMANDS = {"left_gripper": "position_control_gripper_left", "right_gripper": "position_control_gripper_right"}
SERVICE_TIMEOUT = 2.0     # s a service waits for the tick that applies its request
# Commands whose accepted outcome is logged (the others are streams, or log through the tick's events)
LOGGED = (FreeDrive, HoldInWorld, BaseFollowsHands, PayloadChange, PlannedMove, RemoteSignal, Retune)
RECENT = 5                # rejected commands, guard reports and chassis warnings kept for the status
WAIT_LOG_PERIOD = 2.0     # s between "waiting for feedback" lines
# s of waiting after which a feedback topic that has publishers but delivers nothing is reported as such (Fast DDS
# 2.14's shared memory can leave a subscriber restarted after a crash matched and without data: Fast-DDS#5053)
STARVED_AFTER = 6.0
FEEDBACK_KEYS = {group: key for key, group in
                 {**JOINT_FEEDBACK, **GRIPPER_FEEDBACK, "feedback_chassis": CHASSIS}.items()}
FOREIGN_CHECKS = 2        # consecutive graph checks that confirm another publisher of a motor topic
STATUS_ALIVE = 2.0        # s: another controller whose status is older than this is gone
DRIVER_OFFSET_WINDOW = 200  # feedback messages over which the driver's clock offset is estimated
GC_THRESHOLD = 20_000     # allocations between collections of the youngest generation (Python's default: 700)
SWITCH_INTERVAL = 5e-4    # s (Python's default: 5e-3)


class Every:
    """True once per ``period`` seconds of the monotonic ``now`` given to :meth:`due`, the first time ``phase``
    seconds after the first call (outputs of different rates given different phases rarely fall on one tick)."""

    def __init__(self, rate_hz: float, phase: float = 0.0) -> None:
        self.period = 1.0 / rate_hz
        self.phase = phase
        self.next: float | None = None

    def due(self, now: float) -> bool:
        if self.next is None:
            self.next = now + self.phase
        if now < self.next:
            return False
        self.next = max(self.next + self.period, now)
        return True


class ControllerNode(Node):
    """ROS 2 adapter of the supervised whole-body controller; :meth:`start` the loop, :meth:`stop` it."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        super().__init__("r1_wbc")
        self.robot = robot
        self.config = config
        self.topics = topics = config.topics
        self.core = SupervisedTick(robot, config)
        self.state = RobotState(robot)  # touched by the loop thread only
        # Written by callbacks, taken by the loop (single assignments and deque operations: atomic under the GIL).
        self._battery: BatteryReading | None = None
        self._inbox: deque[tuple[Command, Future | None]] = deque()
        self._foreign: dict[str, tuple[str, ...]] = {}  # confirmed other publishers per motor topic
        # Motor publishers exist only for the groups we command (written by the graph timer; a yielded group has
        # none, so that another r1_wbc controller does not take this one for a foreign commander and yield too).
        self.motor_pubs: dict[str, Publisher] = {}
        self._commanding: set[str] = set(MOTOR_TOPICS)  # written by the loop: groups it has commands for
        self._seen_foreign: dict[str, int] = {group: 0 for group in MOTOR_TOPICS}  # consecutive checks
        self._graph_checked = False
        self._graph_since: float | None = None  # the first look at the ROS graph (discovery runs from then on)
        self._driver_since: float | None = None  # the first look that listed the driver's joint feedback publishers
        self.started_at = time.time()  # s, wall clock: which of two r1_wbc controllers came first
        self._others: dict[str, tuple[float, float]] = {}  # other controllers: id → (started_at, last status seen)
        self._acknowledge = False  # set by a reset: the graph timer takes over from the publishers there then
        self._acknowledged: dict[str, set[tuple[str, str]]] = {group: set() for group in MOTOR_TOPICS}
        self._clock_offset = time.time() - time.monotonic()  # s, wall clock minus monotonic clock
        # The loop's own bookkeeping.
        self._rejected: deque[str] = deque(maxlen=RECENT)
        self._rejected_count = 0
        self._guard_reports: deque[str] = deque(maxlen=RECENT)
        self._chassis_warnings: deque[str] = deque(maxlen=RECENT)
        self._last_wait_log = 0.0
        self._waiting_since: float | None = None  # the first tick that waited for feedback
        self._missing: list[str] = []
        self._last_stamps: dict[str, float] = {}  # (executor thread) the latest stamp of each user target topic
        self._client_offset = 0.0                 # s, arrival (wall) minus stamp of the latest stamped target
        self._driver_offsets: deque[float] = deque(maxlen=DRIVER_OFFSET_WINDOW)  # (loop thread) arrival − stamp
        self.controller_id = f"{socket.gethostname()}:{os.getpid()}"
        publish = config.publish
        period = 1.0 / config.control_rate_hz
        self._every = {"gripper": Every(publish.gripper_rate_hz), "hands": Every(publish.hand_pose_rate_hz, period),
                       "odometry": Every(publish.odometry_rate_hz, 2 * period),
                       "status": Every(publish.status_rate_hz, 3 * period)}

        qos = config.qos
        listen = QoSProfile(depth=qos.depth, history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE,
                            reliability=ReliabilityPolicy.BEST_EFFORT if qos.subscriptions == "best_effort"
                            else ReliabilityPolicy.RELIABLE)
        self._command_qos = QoSProfile(depth=qos.depth, history=HistoryPolicy.KEEP_LAST,
                                       reliability=ReliabilityPolicy.RELIABLE if qos.commands == "reliable"
                                       else ReliabilityPolicy.BEST_EFFORT)
        # Driver feedback, taken by the loop (_take_feedback): the newest message of each topic, serialized.
        self._feedback_node = Node(f"{self.get_name()}_feedback", context=self.context)
        newest = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE,
                            reliability=listen.reliability)
        feedback_types = {**{key: JointState for key in (*JOINT_FEEDBACK, *GRIPPER_FEEDBACK, "feedback_chassis")},
                          **{f"feedback_status_{key}": FeedbackStatus for key in STATUS_GROUPS}}
        if config.tilt.source == IMU_KEY:
            feedback_types[IMU_KEY] = Imu
        self._feedback: dict[str, Subscription] = {
            key: self._feedback_node.create_subscription(msg_type, topics.name(key), not_spun, newest, raw=True)
            for key, msg_type in feedback_types.items()}

        self.stroke_pubs = {g: self.create_publisher(Float32, topics.name(k), self._command_qos)
                            for g, k in GRIPPER_COMMANDS.items()}
        self.pose_pubs = {arm: self.create_publisher(PoseStamped, topics.name(f"pose_ee_arm_{side}"), 10)
                          for side, arm in SIDES.items()}
        self.floating_base_pub = self.create_publisher(PoseStamped, topics.name("pose_floating_base"), 10)
        self.odom_pub = self.create_publisher(Odometry, topics.name("odom"), 10)
        self.chassis_speed_pub = self.create_publisher(TwistStamped, topics.name("chassis_speed"), 10)
        # Written as bytes (codec.StampedDoublesWriter): building the messages in rclpy cost the loop 6 % of its tick
        self._hand_writer = codec.StampedDoublesWriter(TORSO_FRAME, codec.POSE_VALUES)
        self._floating_base_writer = codec.StampedDoublesWriter(BASE_FRAME, codec.POSE_VALUES)
        self._odometry_writer = codec.StampedDoublesWriter(ODOM_FRAME, codec.ODOMETRY_VALUES, BASE_FRAME)
        self._speed_writer = codec.StampedDoublesWriter(BASE_FRAME, codec.TWIST_VALUES)
        self.status_pub = self.create_publisher(ControllerStatus, topics.name("status"), 10)
        self.create_subscription(ControllerStatus, topics.name("status"), self._on_status, 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.name("diagnostics"), 10)

        for side, arm in SIDES.items():
            gripper = f"{side}_gripper"
            self.create_subscription(PoseStamped, topics.name(f"target_pose_arm_{side}"),
                                     lambda msg, a=arm: self._on_pose_target(a, msg), listen)
            self.create_subscription(JointState, topics.name(f"target_joint_state_arm_{side}"),
                                     lambda msg, a=arm: self._on_joint_target(a, msg), listen)
            self.create_subscription(Float32, topics.name(f"target_gripper_{side}"),
                                     lambda msg, g=gripper: self._on_stroke_target(g, msg), listen)
            self.create_subscription(JointState, topics.name(f"target_position_gripper_{side}"),
                                     lambda msg, g=gripper: self._on_gripper_joint_state(g, msg), listen)
            self.create_service(SetBool, f"/r1_wbc/free_drive_{side}", lambda request, response, a=arm:
                                self._srv_switch(FreeDrive(a, bool(request.data)), response))
            self.create_service(SetBool, f"/r1_wbc/hold_in_world_{side}", lambda request, response, a=arm:
                                self._srv_switch(HoldInWorld(a, bool(request.data)), response))
            payload = config.payloads[arm]
            self.declare_parameter(f"payload_{side}_mass", float(payload.mass))
            self.declare_parameter(f"payload_{side}_com", [float(c) for c in payload.com])
        self.create_subscription(JointState, topics.name("target_joint_state_torso"),
                                 lambda msg: self._on_joint_target("torso", msg), listen)
        self.create_subscription(TwistStamped, topics.name("target_speed_torso"), self._on_torso_twist, listen)
        chassis_type = TwistStamped if topics.chassis_target_type == "TwistStamped" else Twist
        self.create_subscription(chassis_type, topics.name("target_speed_chassis"),
                                 lambda msg: self._on_twist("target_speed_chassis", msg), listen)
        self.create_subscription(Twist, topics.name("cmd_vel"), lambda msg: self._on_twist("cmd_vel", msg), listen)
        self.create_subscription(Twist, topics.name("chassis_acc_limit"), self._on_acceleration_limit, listen)
        self.create_subscription(Bool, topics.name("brake_mode"), lambda msg: self._queue(BaseBrake(msg.data)), listen)
        self.create_subscription(ControllerSignalStamped, topics.name("controller"), self._on_controller, listen)
        self.create_subscription(Bms, topics.name("bms"), self._on_bms, listen)
        self.create_subscription(Bool, topics.name("estop"), self._on_estop, listen)
        self.create_service(SetBool, "/r1_wbc/base_follows_hands", lambda request, response:
                            self._srv_switch(BaseFollowsHands(bool(request.data)), response))
        self.create_service(Trigger, "/r1_wbc/estop", self._srv_estop)
        self.create_service(Trigger, "/r1_wbc/reset", self._srv_reset)
        self.add_on_set_parameters_callback(self._on_parameters)
        # /joint_states, /robot_description, /tf, /tf_static; the config keys as parameters (live ones: Retune).
        self.robot_state = RobotStatePublisher(self, robot, config) if publish.robot_state else None
        self.config_parameters = ConfigParameters(self, robot, config, self._queue, self.robot_state)
        self.create_timer(publish.graph_check_period, self._manage_motor_topics)
        # One-shot hand targets and /r1_wbc/plan_hands through the planner, where one runs (r1_wbc.ros.plan_link).
        self.planner = PlannerLink(self, robot, config.planning, self._note_rejection,
                                   lambda text: self.get_logger().warning(text))
        self.plan_hands = PlanHandsServer(robot, self._queue, config.planning.timeout + SERVICE_TIMEOUT)
        self._status: ControllerStatus | None = None  # built by the loop, published by these timers
        self._sent_status: ControllerStatus | None = None
        self.create_timer(1.0 / publish.status_rate_hz, self._send_status)
        self.create_timer(1.0 / publish.diagnostics_rate_hz, self._send_diagnostics)

        self.loop = DeadlineLoop(1.0 / config.control_rate_hz, self._tick, self._on_tick_error,
                                 realtime_priority=config.realtime_priority)
        self.get_logger().info(f"controller at {config.control_rate_hz:g} Hz; waiting for driver feedback")

    def start(self) -> None:
        """Start the control loop (its own thread).

        Two interpreter settings serve its timing: what exists now lives as long as the node, so it is frozen out of
        the garbage collector's scans (and the youngest generation is collected less often, each collection a pause
        of the tick that triggers it); and a thread holding the GIL is asked to hand it over after
        :data:`SWITCH_INTERVAL` instead of Python's 5 ms, so that the loop, woken at its deadline, waits no longer
        for a callback in the executor's thread."""
        gc.freeze()
        gc.set_threshold(GC_THRESHOLD, *gc.get_threshold()[1:])
        sys.setswitchinterval(SWITCH_INTERVAL)
        self.loop.start()

    def stop(self) -> None:
        """Stop the control loop after its current tick, and the plan_hands service."""
        self.loop.stop()
        self.plan_hands.close()

    def destroy_node(self) -> None:
        self._feedback_node.destroy_node()
        super().destroy_node()

    # --- callbacks: store, never compute --------------------------------------------------------------

    def _queue(self, command: Command, reply: Future | None = None) -> None:
        self._inbox.append((command, reply))

    def _reject(self, reason: str) -> None:
        """A command refused before it reached the queue (malformed, stale): logged, and in the status."""
        self._queue(_Rejected(reason))

    def _check_stamp(self, key: str, stamp: Time, what: str) -> float:
        """A user target's stamp (s; zero: none), returned. It orders the targets of one topic (an older one than the
        last is refused); only with ``clocks.clients_synchronised`` does its age count (``cartesian.max_target_age``).
        """
        seconds = codec.stamp_to_seconds(stamp)
        if seconds == 0.0:
            return 0.0
        self._client_offset = time.time() - seconds
        if self.config.clocks.clients_synchronised:
            check_age(seconds, self._ros_now(), self.config.cartesian.max_target_age, what)
        last = self._last_stamps.get(key)
        if last is not None and seconds < last:
            raise CommandError(f"{what}: stamped {last - seconds:.3f} s before the previous one on this topic "
                               "(out of order)")
        self._last_stamps[key] = seconds
        return seconds

    def _on_pose_target(self, arm: str, msg: PoseStamped) -> None:
        try:
            stamp = self._check_stamp(f"pose {arm}", msg.header.stamp, f"{arm} pose target")
            p, o = msg.pose.position, msg.pose.orientation
            self._queue(pose_request(self.robot, arm, msg.header.frame_id, np.array([p.x, p.y, p.z]),
                                     np.array([o.x, o.y, o.z, o.w]), stamp))
        except CommandError as exc:
            self._reject(str(exc))

    def _on_joint_target(self, group: str, msg: JointState) -> None:
        try:
            stamp = self._check_stamp(f"joints {group}", msg.header.stamp, f"{group} joint target")
            self._queue(joint_target(self.config, group, list(msg.name), list(msg.position), list(msg.velocity),
                                     stamp))
        except CommandError as exc:
            self._reject(str(exc))

    def _on_torso_twist(self, msg: TwistStamped) -> None:
        """``target_speed_torso``: the torso moves its top in x, z, pitch and yaw (linear.y and angular.x, which it
        cannot, are ignored)."""
        try:
            stamp = self._check_stamp("torso twist", msg.header.stamp, "torso twist")
            twist = msg.twist
            self._queue(TorsoTwist(twist.linear.x, twist.linear.z, twist.angular.y, twist.angular.z, stamp))
        except CommandError as exc:
            self._reject(str(exc))

    def _on_stroke_target(self, gripper: str, msg: Float32) -> None:
        try:
            self._queue(StrokeTarget(gripper, codec.decode_stroke(msg, f"{gripper} stroke")))
        except codec.CodecError as exc:
            self._reject(str(exc))

    def _on_gripper_joint_state(self, gripper: str, msg: JointState) -> None:
        """The vendor's ROS 2 gripper target: ``position[0]`` = stroke (mm, 0 closed … 100 open)."""
        what = f"{gripper} stroke target"
        try:
            self._check_stamp(f"gripper {gripper}", msg.header.stamp, what)
            if len(msg.position) < 1:
                raise CommandError(f"{what}: position is empty, expected [stroke_mm]")
            self._queue(StrokeTarget(gripper, codec.decode_stroke(Float32(data=float(msg.position[0])), what)))
        except (CommandError, codec.CodecError) as exc:
            self._reject(str(exc))

    def _on_twist(self, key: str, msg: Twist | TwistStamped) -> None:
        if isinstance(msg, TwistStamped):
            try:
                self._check_stamp(key, msg.header.stamp, f"{self.topics.name(key)} twist")
            except CommandError as exc:
                self._reject(str(exc))
                return
            msg = msg.twist
        self._queue(BaseTwist(msg.linear.x, msg.linear.y, msg.angular.z, self.topics.name(key)))

    def _on_acceleration_limit(self, msg: Twist) -> None:
        self._queue(BaseAccelerationLimits(msg.linear.x, msg.linear.y, msg.angular.z))

    def _on_controller(self, msg: ControllerSignalStamped) -> None:
        data = msg.data
        self._queue(RemoteSignal(data.mode, {name: getattr(data, name) for name in STICK_AXES}))

    def _on_bms(self, msg: Bms) -> None:
        self._battery = BatteryReading(msg.voltage, msg.current, msg.capital, time.monotonic())

    def _on_estop(self, msg: Bool) -> None:
        if msg.data:
            self._queue(EmergencyStop(f"{self.topics.name('estop')} true"))
        else:
            self.get_logger().info("estop false received: the emergency stop stays latched until /r1_wbc/reset",
                                   throttle_duration_sec=2.0)

    def _call(self, command: Command) -> Outcome:
        """Queue ``command`` and wait for the tick that applies it."""
        reply: Future = Future()
        self._queue(command, reply)
        try:
            return reply.result(timeout=SERVICE_TIMEOUT)
        except FutureTimeout:
            return Outcome(False, f"the control loop did not answer within {SERVICE_TIMEOUT:g} s")

    def _srv_switch(self, command: FreeDrive | HoldInWorld | BaseFollowsHands, response: SetBool.Response):
        """A SetBool service: ``command`` applied by the next tick, its outcome the response."""
        outcome = self._call(command)
        response.success, response.message = outcome.accepted, outcome.message
        return response

    def _srv_estop(self, _request: Trigger.Request, response: Trigger.Response):
        outcome = self._call(EmergencyStop("/r1_wbc/estop"))
        response.success, response.message = outcome.accepted, outcome.message
        return response

    def _srv_reset(self, _request: Trigger.Request, response: Trigger.Response):
        self._acknowledge = True
        outcome = self._call(SafetyReset())
        response.success, response.message = outcome.accepted, outcome.message
        return response

    def _on_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Payload parameters: validated here, applied by the next tick. A parameter not in this call keeps its
        declared value (rclpy may deliver the parameters of one request in separate calls)."""
        given = {parameter.name: parameter.value for parameter in parameters}
        for side, arm in SIDES.items():
            mass_name, com_name = f"payload_{side}_mass", f"payload_{side}_com"
            if mass_name not in given and com_name not in given:
                continue
            mass = given[mass_name] if mass_name in given else self.get_parameter(mass_name).value
            com = given[com_name] if com_name in given else self.get_parameter(com_name).value
            try:
                payload = Payload(float(mass), tuple(float(c) for c in com))
            except (ValueError, TypeError) as exc:
                name = mass_name if mass_name in given else com_name
                return SetParametersResult(successful=False, reason=f"{name}: {exc}")
            self._queue(PayloadChange(arm, payload.mass, payload.com))
        return SetParametersResult(successful=True)

    def _manage_motor_topics(self) -> None:
        """Find other publishers of our motor topics on the ROS graph, and keep a publisher of our own exactly for
        the groups the loop commands (created only where nobody else publishes).

        Our own publisher is one entry of this node's name and namespace. Another r1_wbc controller has the same
        name: its entries count if it started before this one (its status says when) or while no status of it has
        arrived; a younger one yields to us on its own. Any other publisher counts once it has been seen on
        :data:`FOREIGN_CHECKS` consecutive checks (a stalled process's discovery can list an entry twice for a
        moment), or at once where we have no publisher of our own on the topic. No publisher is created while any
        other one is listed, nor before the graph has settled: ``publish.graph_settle_time`` from the first look
        (discovery shows an older controller), and the driver's feedback publishers listed for a second."""
        me = (self.get_name(), self.get_namespace())
        now = time.monotonic()
        alive = [started for started, seen in list(self._others.values()) if now - seen < STATUS_ALIVE]
        older = any(started < self.started_at for started in alive)
        # Counted from the first look, not from the node's construction: under load the construction takes seconds
        # in which discovery has barely run (a second controller then created its publishers beside the first's).
        self._graph_since = now if self._graph_since is None else self._graph_since
        settled = self._graph_checked or (now - self._graph_since >= self.config.publish.graph_settle_time
                                          and self._discovered_driver(now))
        foreign = {}
        acknowledge, self._acknowledge = self._acknowledge, False
        for group, key in MOTOR_TOPICS.items():
            topic = self.topics.name(key)
            infos = self.get_publishers_info_by_topic(topic)
            publishers = [(info.node_name, info.node_namespace) for info in infos]
            if group in self.motor_pubs and me in publishers:
                publishers.remove(me)
            if not older and alive:  # the other r1_wbc controllers are younger: they yield to this one
                publishers = [p for p in publishers if p != me]
            # (With none heard from yet, an entry of our name is one whose age is not known: it counts until its
            # status says it is younger, so a slow discovery of the older one's status cannot make two publishers.)
            if acknowledge:  # /r1_wbc/reset: take over from the publishers there now
                self._acknowledged[group] = set(publishers)
            self._acknowledged[group] &= set(publishers)  # one that left and comes back counts again
            publishers = [p for p in publishers if p not in self._acknowledged[group]]
            self._seen_foreign[group] = self._seen_foreign[group] + 1 if publishers else 0
            # Without a publisher of our own there is nothing to lose by yielding at first sight: a newcomer that
            # waited for confirmation would report, and compute, a group it cannot command.
            confirmed = (self._seen_foreign[group] >= FOREIGN_CHECKS or (older and me in publishers)
                         or (bool(publishers) and group not in self.motor_pubs))
            foreign[group] = tuple(sorted(f"{ns.rstrip('/')}/{name}" for name, ns in publishers)) if confirmed else ()
            if foreign[group] and foreign[group] != self._foreign.get(group):  # for a post-mortem of the graph
                self.get_logger().info(f"{topic}: publishers on the graph: " + "; ".join(
                    f"{info.node_namespace.rstrip('/')}/{info.node_name} gid {bytes(info.endpoint_gid).hex()} "
                    f"{info.qos_profile.reliability.name.lower()}" for info in infos))
            wanted = group in self._commanding
            if wanted and settled and not publishers and group not in self.motor_pubs:
                self.motor_pubs[group] = self.create_publisher(MotorControl, topic, self._command_qos)
            elif not wanted and group in self.motor_pubs:
                self.destroy_publisher(self.motor_pubs.pop(group))
        self._foreign = foreign
        self._graph_checked = settled

    def _discovered_driver(self, now: float) -> bool:
        """Whether the driver's joint feedback publishers have been on the graph for :data:`FOREIGN_CHECKS` graph
        periods: evidence that discovery has reached the participants that were there before us, which a settle
        time alone is not on a loaded machine (the soak once saw a newcomer publish beside a running controller)."""
        if not all(self.count_publishers(self.topics.name(key)) for key in JOINT_FEEDBACK):
            self._driver_since = None
            return False
        self._driver_since = now if self._driver_since is None else self._driver_since
        return now - self._driver_since >= FOREIGN_CHECKS * self.config.publish.graph_check_period

    def _on_status(self, msg: ControllerStatus) -> None:
        """Another r1_wbc controller's status (ours comes back too): who it is and when it started."""
        if msg.controller_id != self.controller_id:
            self._others[msg.controller_id] = (msg.started_at, time.monotonic())

    # --- the loop -------------------------------------------------------------------------------------

    def _ros_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _stamp(self, now: float) -> float:
        """``now`` (s, monotonic) on the wall clock (ROS time), so that command stamps are exactly as far apart as
        the periods the core advances by. The offset between the clocks is re-read when it moved by over 1 ms (a
        clock step), from a pair of readings not split by a thread switch."""
        before = time.monotonic()
        wall = time.time()
        after = time.monotonic()
        if after - before < 5e-5 and abs(wall - 0.5 * (before + after) - self._clock_offset) > 1e-3:
            self._clock_offset = wall - 0.5 * (before + after)
        return now + self._clock_offset

    def _on_tick_error(self, exc: BaseException) -> None:
        self.get_logger().error(f"control tick failed: {type(exc).__name__}: {exc}", throttle_duration_sec=1.0)

    def _latency(self, wall: float, stamp: float) -> float:
        """How late a feedback message arrived (s): arrival (wall clock) minus the driver's stamp where the driver's
        clock is ours (``clocks.driver_synchronised``), else 0 (then only arrival times count). Either way the
        difference feeds the estimate of the driver's clock offset for the status."""
        if stamp <= 0.0:
            return 0.0
        self._driver_offsets.append(wall - stamp)
        return wall - stamp if self.config.clocks.driver_synchronised else 0.0

    def _take(self, key: str) -> tuple[bytes, float, float] | None:
        """The newest message of feedback topic ``key`` not taken yet (None: none arrived since the last take),
        with its arrival on the monotonic clock and on the wall clock (s), from the middleware's reception time."""
        taken = None
        for taken in take_all(self._feedback[key]):  # one at most: each keeps only the newest
            pass
        if taken is None:
            return None
        data, info = taken
        wall = info["received_timestamp"] * 1e-9 or time.time()  # zero where the middleware keeps none
        return data, wall - self._clock_offset, wall

    def _take_feedback(self) -> None:
        """Decode the newest feedback of each topic that arrived since the last tick into the state (stale copies
        are skipped by stamp)."""
        state, topics = self.state, self.topics
        for key in self._feedback:
            entry = self._take(key)
            if entry is None:
                continue
            data, received, wall = entry
            try:
                if key == "feedback_chassis":
                    feedback = codec.decode_chassis_feedback(codec.parse_joint_state(data), topics.name(key))
                    if state.update_chassis(feedback, received, self._latency(wall, feedback.stamp)):
                        self.core.chassis.update_odometry(feedback)
                elif key in JOINT_FEEDBACK:
                    group = JOINT_FEEDBACK[key]
                    fields = codec.parse_joint_state(data)
                    feedback = (codec.decode_torso_feedback(fields, topics.name(key)) if group == "torso"
                                else codec.decode_arm_feedback(fields, topics.name(key))[0])
                    state.update_joints(group, feedback, received, self._latency(wall, feedback.stamp))
                elif key == IMU_KEY:
                    state.imu = ImuReading(codec.decode_imu_orientation(data, topics.name(key)), received)
                elif key in GRIPPER_FEEDBACK:
                    fields = codec.parse_joint_state(data)
                    stroke = codec.decode_gripper_feedback(fields, topics.name(key))
                    state.update_stroke(GRIPPER_FEEDBACK[key], stroke, received, self._latency(wall, fields.stamp))
                else:
                    group = STATUS_GROUPS[key.removeprefix("feedback_status_")]
                    state.update_driver_status(group, codec.decode_status(deserialize_message(data, FeedbackStatus),
                                                                          group).errors)
            except codec.CodecError as exc:
                self.get_logger().error(f"rejected feedback: {exc}", throttle_duration_sec=1.0)
        state.battery = self._battery
        state.assemble()

    def _take_commands(self) -> tuple[list[Command], list[Future | None]]:
        commands, replies = [], []
        while self._inbox:
            command, reply = self._inbox.popleft()
            if isinstance(command, _Rejected):
                self._note_rejection(command.reason)
                continue
            commands.append(command)
            replies.append(reply)
        return commands, replies

    def _note_rejection(self, reason: str) -> None:
        self._rejected_count += 1
        self._rejected.append(f"{time.strftime('%H:%M:%S')} {reason}")
        self.get_logger().warning(f"rejected: {reason}", throttle_duration_sec=0.5)

    def _tick(self, now: float, period: float) -> None:
        # The tick's start on ROS time, the stamp of every command it sends: the ROS clock read now, less the time
        # since the loop's monotonic reading (so that stamps are as far apart as the periods the core advances by).
        stamp = self._stamp(now)
        self._take_feedback()
        if self.robot_state is not None:
            self.robot_state.take(self.state, self.core.chassis.odometry, stamp)
        commands, replies = self._take_commands()
        core = self.core
        missing = self.state.missing()
        if not core.started:
            if not core.ready(self.state) or not self._graph_checked:
                self._answer(commands, replies, core.before_start(commands, self.state, now))
                if now - self._last_wait_log > WAIT_LOG_PERIOD:
                    self._last_wait_log = now
                    self.get_logger().info(f"waiting for feedback from: {', '.join(missing)}")
                    self._report_starved(missing, now)
                self._publish_status(now, stamp)
                return
            core.start(self.state, now)
            self.get_logger().info("feedback from torso and arms: holding the measured pose" +
                                   (f"; still no feedback from {', '.join(missing)}" if missing else "") +
                                   f" (loop thread: {self.loop.scheduling})")
        elif missing != self._missing:
            arrived = [group for group in self._missing if group not in missing]
            if arrived:
                self.get_logger().info(f"feedback from {', '.join(arrived)}: commanding it")
        self._missing = missing
        commands, replies = self.planner.route(commands, replies, now, core.controller, self.state.q)
        output = core.step(self.state, now, period, commands, self._foreign)
        commanding = {group for group, command in output.commands.items() if command is not None}
        if output.chassis is not None or output.directives.get(CHASSIS, RUN).action != Action.YIELD:
            commanding.add(CHASSIS)
        self._commanding = commanding
        publishers = self.motor_pubs
        for group, command in output.commands.items():
            if command is not None and group in publishers:
                publishers[group].publish(codec.serialize_motor_command(command, stamp, name=group))
        if output.chassis is not None and CHASSIS in publishers:
            publishers[CHASSIS].publish(codec.serialize_chassis_command(output.chassis, stamp))
        self._answer(commands, replies, output.outcomes)
        for event in output.events:
            self._log(event)
        if self._every["gripper"].due(now):
            for gripper, stroke in output.strokes_mm.items():
                self.stroke_pubs[gripper].publish(codec.encode_stroke(stroke))
        if self._every["hands"].due(now):
            self._publish_hand_poses(stamp)
        if self._every["odometry"].due(now):
            self._publish_odometry()
        self._publish_status(now, stamp)

    def _report_starved(self, missing: list[str], now: float) -> None:
        """Warn, after :data:`STARVED_AFTER` s of waiting, of feedback topics that have publishers on the graph but
        have delivered nothing: a transport fault, not a driver that is down."""
        self._waiting_since = now if self._waiting_since is None else self._waiting_since
        if now - self._waiting_since < STARVED_AFTER:
            return
        topics = [self.topics.name(FEEDBACK_KEYS[group]) for group in missing]
        starved = [topic for topic in topics if self.count_publishers(topic)]
        if starved:
            self.get_logger().warning(
                f"{', '.join(starved)}: published on the graph, but nothing has arrived in "
                f"{now - self._waiting_since:.0f} s. If this controller was restarted after a crash beside a running "
                "driver, Fast DDS's shared-memory transport may have left it without data (eProsima/Fast-DDS#5053): "
                "restart the driver, or run both over loopback UDP (ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, "
                "FASTRTPS_DEFAULT_PROFILES_FILE=configs/fastdds_loopback_udp.xml)")

    def _answer(self, commands: list[Command], replies: list[Future | None], outcomes: tuple[Outcome, ...]) -> None:
        for command, reply, outcome in zip(commands, replies, outcomes):
            if reply is not None:
                reply.set_result(outcome)
            if not outcome.accepted and not isinstance(command, SafetyReset):
                self._note_rejection(outcome.message)
            elif outcome.warning:
                self._chassis_warnings.append(outcome.message)
                self.get_logger().warning(outcome.message, throttle_duration_sec=1.0)
            elif isinstance(command, LOGGED) and outcome.message:
                self.get_logger().info(outcome.message)

    def _log(self, event: Event) -> None:
        if event.source == "safety" and event.text.startswith("corrected"):
            self._guard_reports.append(event.text)
        # One call site per severity: rclpy refuses a call site whose severity changes between calls.
        logger = self.get_logger()
        text = f"safety: {event}" if event.level >= Level.WARNING and event.source != "ik" else str(event)
        if event.level >= Level.ERROR:
            logger.error(text)
        elif event.level >= Level.WARNING:
            logger.warning(text)
        else:
            logger.info(text)

    def _publish_status(self, now: float, stamp: float) -> None:
        """Build the status (the loop's own state, read here) at the status rate; the executor thread publishes
        it, and the diagnostics made from it, so that their serialization costs the loop nothing."""
        if self._every["status"].due(now):
            report = NodeReport(self.controller_id, self.started_at, list(self._rejected), self._rejected_count,
                                list(self._chassis_warnings), list(self._guard_reports),
                                min(self._driver_offsets, default=0.0), self._client_offset,
                                self.planner.state())
            self._status = controller_status(self.core, self.state, now, stamp, self.loop.timing.report(), report)

    def _send_status(self) -> None:
        status = self._status
        if status is not None and status is not self._sent_status:
            self._sent_status = status
            self.status_pub.publish(status)

    def _send_diagnostics(self) -> None:
        if self._status is not None:
            self.diagnostics_pub.publish(diagnostics(self._status))

    def _publish_hand_poses(self, stamp: float) -> None:
        """The measured gripper links in torso_link4 and, as the vendor's ``pose_floating_base``, torso_link4 (the
        arms' floating base) in base_link."""
        poses = self.robot.frame_poses(self.state.q, [TORSO_FRAME, *GRIPPER_FRAMES.values()], BASE_FRAME)
        torso = poses[TORSO_FRAME]
        for arm in ARMS:
            hand = torso.actInv(poses[GRIPPER_FRAMES[arm]]).homogeneous
            self.pose_pubs[arm].publish(self._hand_writer.serialize(stamp, codec.pose_values(hand)))
        self.floating_base_pub.publish(self._floating_base_writer.serialize(stamp,
                                                                            codec.pose_values(torso.homogeneous)))

    def _publish_odometry(self) -> None:
        odometry = self.core.chassis.odometry
        if odometry.stamp is None:
            return
        twist = odometry.twist
        velocity = [twist.vx, twist.vy, 0.0, 0.0, 0.0, twist.omega]
        pose = [odometry.x, odometry.y, 0.0, 0.0, 0.0, math.sin(odometry.yaw / 2.0), math.cos(odometry.yaw / 2.0)]
        unknown = [0.0] * 36  # covariances: not estimated
        self.odom_pub.publish(self._odometry_writer.serialize(odometry.stamp, pose + unknown + velocity + unknown))
        self.chassis_speed_pub.publish(self._speed_writer.serialize(odometry.stamp, velocity))  # the vendor's speed


class _Rejected:
    """A command refused in a callback, queued so that the loop reports it with the others."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
