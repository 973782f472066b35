"""The controller on ROS 2: ``r1-wbc run``.

Subscribes to the driver's feedback, waits (saying so) until every group has reported, then runs
:class:`r1_wbc.control.controller.WholeBodyController` at the configured rate and publishes
``/motion_control/control_{arm_left,arm_right,torso}`` and the grippers' position commands.

User side (names in ``configs/r1.yaml``; the vendor's by default): hand pose targets
(``/motion_target/target_pose_arm_*``, PoseStamped), joint targets (``/motion_target/target_joint_state_*``,
JointState), gripper strokes (``/r1_wbc/target_gripper_*``, Float32 mm). Outputs: the measured hand poses
(``/motion_control/pose_ee_arm_*``, frame ``torso_link4``) and a status (``/r1_wbc/status``, DiagnosticArray).
The base: twists on ``/motion_target/target_speed_chassis`` and ``/cmd_vel``, acceleration limits on
``/motion_target/chassis_acc_limit``, ``/motion_target/brake_mode``, ``/controller`` (mode 2: hands off the
chassis) → ``/motion_control/control_chassis``; odometry on ``/odom``.
Rejected commands are logged with their reason, reported in the status, and change nothing.

Services (std_srvs/SetBool): ``/r1_wbc/free_drive_left`` and ``/r1_wbc/free_drive_right`` (true: free-drive,
false: hold where the arm is).

Safety (:mod:`r1_wbc.safety.supervisor`): every command passes the supervisor before it is encoded. Its inputs here: the
driver's feedback times, ``/hdas/feedback_status_*`` error codes, commands on our own motor topics that we did not
publish (another controller), the emergency stop (topic ``/r1_wbc/emergency_stop``, std_msgs/Bool: true engages;
service ``/r1_wbc/estop``, std_srvs/Trigger) and ``/r1_wbc/reset`` (std_srvs/Trigger: releases the e-stop and the
driver faults the driver no longer reports). Its state is in the status under ``r1_wbc/safety``.
Parameters ``payload_{left,right}_mass`` (kg) and ``payload_{left,right}_com`` (m, gripper frame) change the hand
payloads while running.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Twist
from hdas_msg.msg import ControllerSignalStamped, FeedbackStatus, MotorControl
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float32
from std_srvs.srv import SetBool, Trigger

from r1_wbc.base.chassis import ChassisController
from r1_wbc.control.commands import CommandError, check_age, joint_target, pose_target
from r1_wbc.robot.config import R1Config
from r1_wbc.control.controller import WholeBodyController
from r1_wbc.control.dynamics import Payload
from r1_wbc.control.loop import LoopTiming
from r1_wbc.robot.model import ARMS, GRIPPER_FRAMES, MOTOR_GROUPS, TORSO_FRAME, RobotModel
from r1_wbc.ros import codec
from r1_wbc.safety.supervisor import CHASSIS, SafeState, Supervisor
from r1_wbc.control.state import RobotState

ARM_TOPICS = {"left_arm": ("feedback_arm_left", "control_arm_left"),
              "right_arm": ("feedback_arm_right", "control_arm_right")}
GRIPPER_TOPICS = {"left_gripper": ("feedback_gripper_left", "position_control_gripper_left"),
                  "right_gripper": ("feedback_gripper_right", "position_control_gripper_right")}
SIDES = {"left": "left_arm", "right": "right_arm"}
STATUS_PERIOD = 0.1  # s
# Driver status topics (feedback_status_<key>) → our groups.
STATUS_GROUPS = {"arm_left": "left_arm", "arm_right": "right_arm", "torso": "torso", "chassis": "chassis",
                 "gripper_left": "left_gripper", "gripper_right": "right_gripper"}
# Our motor topics, watched for commands that another node publishes.
MOTOR_TOPICS = {"left_arm": "control_arm_left", "right_arm": "control_arm_right", "torso": "control_torso",
                CHASSIS: "control_chassis"}
SENT_STAMPS = 400  # stamps of our own recent commands per topic, to tell them from another node's


class ControllerNode(Node):
    """ROS 2 adapter of the whole-body controller."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        super().__init__("r1_wbc")
        self.config = config
        self.topics = config.topics
        self.state = RobotState(robot)
        self.controller = WholeBodyController(robot, config)
        self.chassis = ChassisController(config, 1.0 / config.control_rate_hz)
        self.supervisor = Supervisor(self.controller, self.chassis, config)
        self._sent: dict[str, tuple[deque, set]] = {group: (deque(), set()) for group in MOTOR_TOPICS}
        self.robot = robot
        self._last_wait_log = 0.0
        self._last_status = 0.0
        self._clamp_reported: set[str] = set()
        self.rejected: list[str] = []
        self.chassis_warnings: list[str] = []
        self.violations: list[str] = []
        self._modes: dict[str, str] = {}
        self.loop_timing = LoopTiming(1.0 / config.control_rate_hz)

        for group, (feedback, _command) in ARM_TOPICS.items():
            self.create_subscription(JointState, self.topics.name(feedback),
                                     lambda msg, info, g=group, k=feedback: self._on_arm(g, k, msg, info), 10)
        self.create_subscription(JointState, self.topics.name("feedback_torso"), self._on_torso, 10)
        for gripper, (feedback, _command) in GRIPPER_TOPICS.items():
            self.create_subscription(JointState, self.topics.name(feedback),
                                     lambda msg, g=gripper, k=feedback: self._on_gripper(g, k, msg), 10)
        self.create_subscription(JointState, self.topics.name("feedback_chassis"), self._on_chassis, 10)
        for key, group in STATUS_GROUPS.items():
            self.create_subscription(FeedbackStatus, self.topics.name(f"feedback_status_{key}"),
                                     lambda msg, g=group: self._on_status(g, msg), 10)
        for group, key in MOTOR_TOPICS.items():  # raw: only the stamp is read, no deserialization at 200 Hz
            self.create_subscription(MotorControl, self.topics.name(key),
                                     lambda data, g=group: self._on_motor_topic(g, data), 50, raw=True)

        self.motor_pubs = {group: self.create_publisher(MotorControl, self.topics.name(command), 10)
                           for group, (_feedback, command) in ARM_TOPICS.items()}
        self.motor_pubs["torso"] = self.create_publisher(MotorControl, self.topics.name("control_torso"), 10)
        self.stroke_pubs = {gripper: self.create_publisher(Float32, self.topics.name(command), 10)
                            for gripper, (_feedback, command) in GRIPPER_TOPICS.items()}
        self.pose_pubs = {arm: self.create_publisher(PoseStamped, self.topics.name(f"pose_ee_arm_{arm.split('_')[0]}"),
                                                     10) for arm in ARMS}
        self.status_pub = self.create_publisher(DiagnosticArray, self.topics.name("status"), 10)

        for side, arm in SIDES.items():
            self.create_subscription(PoseStamped, self.topics.name(f"target_pose_arm_{side}"),
                                     lambda msg, a=arm: self._on_pose_target(a, msg), 10)
            self.create_subscription(JointState, self.topics.name(f"target_joint_state_arm_{side}"),
                                     lambda msg, a=arm: self._on_joint_target(a, msg), 10)
            self.create_subscription(Float32, self.topics.name(f"target_gripper_{side}"),
                                     lambda msg, g=f"{side}_gripper": self._on_stroke_target(g, msg), 10)
        self.create_subscription(JointState, self.topics.name("target_joint_state_torso"),
                                 lambda msg: self._on_joint_target("torso", msg), 10)
        for key in ("target_speed_chassis", "cmd_vel"):
            self.create_subscription(Twist, self.topics.name(key), lambda msg, k=key: self._on_twist(k, msg), 10)
        self.create_subscription(Twist, self.topics.name("chassis_acc_limit"), self._on_acceleration_limit, 10)
        self.create_subscription(Bool, self.topics.name("brake_mode"), lambda msg: self.chassis.set_brake(msg.data),
                                 10)
        self.create_subscription(ControllerSignalStamped, self.topics.name("controller"), self._on_controller, 10)
        self.chassis_pub = self.create_publisher(MotorControl, self.topics.name("control_chassis"), 10)
        self.odom_pub = self.create_publisher(Odometry, self.topics.name("odom"), 10)

        for side, arm in SIDES.items():
            self.create_service(SetBool, f"/r1_wbc/free_drive_{side}",
                                lambda request, response, a=arm: self._srv_free_drive(a, request, response))
            payload = config.payloads[arm]
            self.declare_parameter(f"payload_{side}_mass", float(payload.mass))
            self.declare_parameter(f"payload_{side}_com", [float(c) for c in payload.com])
        self.add_on_set_parameters_callback(self._on_parameters)
        self.create_subscription(Bool, self.topics.name("estop"), self._on_estop, 10)
        self.create_service(Trigger, "/r1_wbc/estop", self._srv_estop)
        self.create_service(Trigger, "/r1_wbc/reset", self._srv_reset)

        self.timer = self.create_timer(1.0 / config.control_rate_hz, self._tick)
        self.get_logger().info(f"controller at {config.control_rate_hz:g} Hz; waiting for driver feedback")

    # --- feedback ---------------------------------------------------------------------------------------

    def _decode(self, decoder, key: str, msg: JointState):
        try:
            return decoder(msg, self.topics.name(key))
        except codec.CodecError as exc:
            self.get_logger().error(f"rejected feedback: {exc}", throttle_duration_sec=1.0)
            return None

    def _receipt(self, info: dict) -> float:
        """When DDS received a message (s, ROS time; system clock), or now when the middleware does not say."""
        received = info.get("received_timestamp") or 0
        return received * 1e-9 if received > 0 else self._now()

    def _on_arm(self, group: str, key: str, msg: JointState, info: dict) -> None:
        decoded = self._decode(codec.decode_arm_feedback, key, msg)
        if decoded is not None and self.state.update_joints(group, decoded[0]):
            self.supervisor.feedback(group, self._receipt(info), decoded[0].stamp)

    def _on_torso(self, msg: JointState, info: dict) -> None:
        feedback = self._decode(codec.decode_torso_feedback, "feedback_torso", msg)
        if feedback is not None and self.state.update_joints("torso", feedback):
            self.supervisor.feedback("torso", self._receipt(info), feedback.stamp)

    def _on_gripper(self, gripper: str, key: str, msg: JointState) -> None:
        stroke = self._decode(codec.decode_gripper_feedback, key, msg)
        if stroke is not None:
            self.state.update_stroke(gripper, stroke)

    def _on_chassis(self, msg: JointState, info: dict) -> None:
        feedback = self._decode(codec.decode_chassis_feedback, "feedback_chassis", msg)
        if feedback is not None and self.state.update_chassis(feedback):
            self.supervisor.feedback(CHASSIS, self._receipt(info), feedback.stamp)
            self.chassis.update_odometry(feedback)
            self._publish_odometry(feedback.stamp)

    def _on_status(self, group: str, msg: FeedbackStatus) -> None:
        self.supervisor.driver_status(group, codec.decode_status(msg, group).errors)

    def _on_motor_topic(self, group: str, data: bytes) -> None:
        """A command (serialized) on one of our motor topics: ours (its stamp is one we sent) or another node's."""
        try:
            stamp = codec.raw_header_stamp(data)
        except codec.CodecError as exc:
            self.get_logger().error(f"{self.topics.name(MOTOR_TOPICS[group])}: {exc}", throttle_duration_sec=1.0)
            return
        if stamp not in self._sent[group][1]:
            self.supervisor.foreign_command(group, self._now())

    def _publish_command(self, group: str, msg: MotorControl) -> None:
        stamps, lookup = self._sent[group]
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        stamps.append(key)
        lookup.add(key)
        if len(stamps) > SENT_STAMPS:
            lookup.discard(stamps.popleft())
        (self.chassis_pub if group == CHASSIS else self.motor_pubs[group]).publish(msg)

    def _on_estop(self, msg: Bool) -> None:
        if msg.data:
            self.supervisor.engage_estop(f"{self.topics.name('estop')} true")  # logged with the safety events
        elif self.supervisor.estop:
            self.get_logger().info("estop false received: the emergency stop stays latched until /r1_wbc/reset",
                                   throttle_duration_sec=2.0)

    def _on_controller(self, msg: ControllerSignalStamped) -> None:
        remote = msg.data.mode == codec.MODE_REMOTE
        if remote != self.chassis.remote:
            self.get_logger().info("remote controller drives the chassis (mode 2): not commanding it" if remote
                                   else "host drives the chassis again (mode 5): resuming from zero speed")
        self.chassis.set_remote(remote)

    # --- user commands ----------------------------------------------------------------------------------

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _reject(self, reason: str) -> None:
        self.get_logger().warning(f"rejected: {reason}", throttle_duration_sec=0.5)
        self.rejected = (self.rejected + [f"{time.strftime('%H:%M:%S')} {reason}"])[-5:]

    def _ready(self, what: str) -> bool:
        if not self.controller.started:
            self._reject(f"{what}: not commanding yet, waiting for driver feedback")
        return self.controller.started

    def _accepted(self, group: str, kind: str) -> None:
        self.supervisor.target_accepted(group, kind, self._now())

    def _on_pose_target(self, arm: str, msg: PoseStamped) -> None:
        if not self._ready(f"{arm} pose target"):
            return
        try:
            check_age(codec.stamp_to_seconds(msg.header.stamp), self._now(), self.config.cartesian.max_target_age,
                      f"{arm} pose target")
            self.state.assemble()
            p, o = msg.pose.position, msg.pose.orientation
            target = pose_target(self.robot, self.state.q, arm, msg.header.frame_id, np.array([p.x, p.y, p.z]),
                                 np.array([o.x, o.y, o.z, o.w]))
            self.controller.set_hand_target(target)
            self._accepted(arm, "pose")
        except CommandError as exc:
            self._reject(str(exc))

    def _on_joint_target(self, group: str, msg: JointState) -> None:
        if not self._ready(f"{group} joint target"):
            return
        try:
            check_age(codec.stamp_to_seconds(msg.header.stamp), self._now(), self.config.cartesian.max_target_age,
                      f"{group} joint target")
            target = joint_target(self.config, group, list(msg.name), list(msg.position), list(msg.velocity))
            self.controller.set_joint_target(target)
            self._accepted(group, "joints")
        except CommandError as exc:
            self._reject(str(exc))

    def _on_twist(self, key: str, msg: Twist) -> None:
        try:
            self.chassis.command_twist(msg.linear.x, msg.linear.y, msg.angular.z, self._now())
        except CommandError as exc:
            self._reject(f"{self.topics.name(key)}: {exc}")
        for warning in self.chassis.warnings:
            self.get_logger().warning(warning, throttle_duration_sec=1.0)
        self.chassis_warnings = (self.chassis_warnings + self.chassis.warnings)[-3:]
        self.chassis.warnings.clear()

    def _on_acceleration_limit(self, msg: Twist) -> None:
        try:
            self.chassis.set_acceleration_limits(msg.linear.x, msg.linear.y, msg.angular.z)
        except CommandError as exc:
            self._reject(str(exc))

    def _on_stroke_target(self, gripper: str, msg: Float32) -> None:
        if not self._ready(f"{gripper} stroke"):
            return
        try:
            self.controller.set_stroke_target(gripper, codec.decode_stroke(msg, f"{gripper} stroke"))
        except (CommandError, codec.CodecError) as exc:
            self._reject(str(exc))

    # --- modes and parameters ---------------------------------------------------------------------------

    def _srv_free_drive(self, arm: str, request: SetBool.Request, response: SetBool.Response):
        if not self.controller.started:
            response.success, response.message = False, "not commanding yet: waiting for driver feedback"
            return response
        self.state.assemble()
        try:
            response.message = self.controller.set_free_drive(arm, request.data, self.state)
        except CommandError as exc:
            response.success, response.message = False, str(exc)
            self._reject(str(exc))
            return response
        response.success = True
        self.get_logger().info(response.message)
        return response

    def _srv_estop(self, _request: Trigger.Request, response: Trigger.Response):
        response.message = self.supervisor.engage_estop("/r1_wbc/estop")
        response.success = True
        return response

    def _srv_reset(self, _request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self.supervisor.reset()
        if response.success:
            self.get_logger().info(f"reset: {response.message}")
        else:
            self.get_logger().warning(f"reset refused: {response.message}")
        return response

    def _on_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        updates = {}
        for parameter in parameters:
            for side, arm in SIDES.items():
                if parameter.name in (f"payload_{side}_mass", f"payload_{side}_com"):
                    current = updates.get(arm, self.controller.dynamics.payloads[arm])
                    mass, com = current.mass, current.com
                    if parameter.name.endswith("_mass"):
                        mass = float(parameter.value)
                    else:
                        com = tuple(float(c) for c in parameter.value)
                    try:
                        updates[arm] = Payload(mass, com)
                    except (ValueError, TypeError) as exc:
                        return SetParametersResult(successful=False, reason=f"{parameter.name}: {exc}")
        for arm, payload in updates.items():
            self.controller.set_payload(arm, payload)
            self.get_logger().info(f"{arm} payload: {payload.mass:g} kg at {list(payload.com)} m")
        return SetParametersResult(successful=True)

    # --- the loop ---------------------------------------------------------------------------------------

    def _tick(self) -> None:
        start = time.perf_counter()
        start_monotonic = time.monotonic()
        self.state.assemble()
        if not self.controller.started:
            missing = self.state.missing()
            if missing:
                now = time.monotonic()
                if now - self._last_wait_log > 2.0:
                    self._last_wait_log = now
                    self.get_logger().info(f"waiting for feedback from: {', '.join(missing)}")
                return
            self.supervisor.start(self.state, self._now())
            self.get_logger().info("feedback from every group: holding the measured pose")
        output = self.supervisor.step(self.state, self._now())
        result = output.result
        self._log_safety()
        modes = {group: mode.value for group, mode in self.controller.modes.items()}
        if modes != self._modes:
            self.get_logger().info("modes: " + ", ".join(f"{g} {m}" for g, m in modes.items()))
            self._modes = modes
        stamp = self._now()
        for group, command in output.commands.items():
            if command is not None:
                self._publish_command(group, codec.encode_motor_command(command, stamp, name=group))
        for gripper, stroke in output.strokes_mm.items():
            self.stroke_pubs[gripper].publish(codec.encode_stroke(stroke))
        if output.chassis is not None:
            self._publish_command(CHASSIS, codec.encode_chassis_command(output.chassis, stamp))
        self._publish_hand_poses(stamp)
        self._report_clamps(result.clamped)
        if self.controller.ik_error:
            self._reject(self.controller.ik_error)
            self.controller.ik_error = ""
        if time.monotonic() - self._last_status >= STATUS_PERIOD:
            self._last_status = time.monotonic()
            self._publish_status(stamp)
        self.loop_timing.record(start_monotonic, time.perf_counter() - start)

    def _log_safety(self) -> None:
        supervisor = self.supervisor
        for event in supervisor.events:
            self.get_logger().warning(f"safety: {event}")
        supervisor.events.clear()
        for report in supervisor.guard.reports:
            self.get_logger().warning(f"safety: corrected an outgoing command: {report}")
        self.violations = (self.violations + supervisor.guard.reports)[-5:]
        supervisor.guard.reports.clear()

    def _safety_status(self, stamp: float) -> DiagnosticStatus:
        supervisor = self.supervisor
        values = supervisor.report(stamp)
        values.update({f"violation_{i}": v for i, v in enumerate(self.violations)})
        unsafe = {g: s.state.value for g, s in supervisor.groups.items() if s.state != SafeState.OK}
        if supervisor.estop:
            level, message = DiagnosticStatus.ERROR, supervisor.estop
        elif unsafe:
            faulted = any(s.fault for s in supervisor.groups.values())
            level = DiagnosticStatus.ERROR if faulted else DiagnosticStatus.WARN
            message = ", ".join(f"{g} {s}" for g, s in unsafe.items())
        else:
            level, message = DiagnosticStatus.OK, "all groups ok"
        return _diagnostic("r1_wbc/safety", level, message, values)

    def _publish_hand_poses(self, stamp: float) -> None:
        poses = self.robot.frame_poses(self.state.q, [GRIPPER_FRAMES[arm] for arm in ARMS], TORSO_FRAME)
        for arm in ARMS:
            self.pose_pubs[arm].publish(_pose_stamped(poses[GRIPPER_FRAMES[arm]].homogeneous, TORSO_FRAME, stamp))

    def _publish_status(self, stamp: float) -> None:
        controller = self.controller
        ik = controller.ik_status()
        statuses = []
        for group in MOTOR_GROUPS:
            tracking = np.abs(self.state.position(group) - controller.q_c[group]).max()
            values = {"mode": controller.modes[group].value, "tracking_error_max_rad": f"{tracking:.5f}",
                      "safety": self.supervisor.groups[group].state.value}
            level, message = DiagnosticStatus.OK, controller.modes[group].value
            if group in ARMS:
                target = controller.hand_targets[group]
                values["target"] = "none" if target is None else np.array2string(target.pose[:3, 3], precision=4)
                hand = ik.hands.get(group)
                if target is not None and hand is not None:
                    values["target_position_error_m"] = f"{hand.position_error:.5f}"
                    values["target_orientation_error_rad"] = f"{hand.orientation_error:.5f}"
                    if hand.reason:
                        level, message = DiagnosticStatus.WARN, f"target not reached: {hand.reason}"
                        values["limited_by"] = hand.reason
            statuses.append(_diagnostic(f"r1_wbc/{group}", level, message, values))
        statuses.append(self._chassis_status())
        statuses.append(self._safety_status(stamp))
        statuses.append(_diagnostic("r1_wbc/ik", DiagnosticStatus.OK, "whole-body IK", {
            "solve_time_s": f"{ik.solve_time:.6f}", "min_collision_distance_m": f"{ik.min_distance:.4f}",
            "closest_pair": ik.closest_pair}))
        loop = self.loop_timing.report()
        statuses.append(_diagnostic("r1_wbc/loop", DiagnosticStatus.OK,
                                    f"control loop at {loop.rate_hz:.1f} Hz of {self.config.control_rate_hz:g}",
                                    {key: f"{value:.6f}" if isinstance(value, float) else str(value)
                                     for key, value in loop.as_dict().items()}))
        statuses.append(_diagnostic("r1_wbc/commands", DiagnosticStatus.WARN if self.rejected else DiagnosticStatus.OK,
                                    self.rejected[-1] if self.rejected else "no rejected command",
                                    {f"rejected_{i}": r for i, r in enumerate(self.rejected)}))
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = codec.seconds_to_stamp(stamp)
        self.status_pub.publish(msg)

    def _chassis_status(self) -> DiagnosticStatus:
        chassis = self.chassis
        odometry = chassis.odometry
        if chassis.remote:
            level, message = DiagnosticStatus.WARN, "remote controller (mode 2): not commanding the chassis"
        elif chassis.brake and not np.any(chassis.commanded_twist):
            level, message = DiagnosticStatus.OK, "braking"
        elif chassis.timed_out:
            level, message = DiagnosticStatus.OK, "no twist command: stopped"
        else:
            level, message = DiagnosticStatus.OK, "driving"
        if self.chassis_warnings:
            level = DiagnosticStatus.WARN
        values = {"commanded_twist": np.array2string(chassis.commanded_twist, precision=4),
                  "target_twist": np.array2string(chassis.target, precision=4),
                  "measured_twist": np.array2string(odometry.twist.as_array(), precision=4),
                  "slip_residual_m_s": f"{odometry.slip:.4f}",
                  "odom_pose": f"{odometry.x:.4f} {odometry.y:.4f} {odometry.yaw:.4f}"}
        values.update({f"warning_{i}": w for i, w in enumerate(self.chassis_warnings)})
        return _diagnostic("r1_wbc/chassis", level, message, values)

    def _publish_odometry(self, stamp: float) -> None:
        odometry = self.chassis.odometry
        msg = Odometry()
        msg.header.stamp = codec.seconds_to_stamp(stamp)
        msg.header.frame_id = "odom"
        msg.child_frame_id = "base_link"
        msg.pose.pose.position.x, msg.pose.pose.position.y = odometry.x, odometry.y
        msg.pose.pose.orientation.z = math.sin(odometry.yaw / 2.0)
        msg.pose.pose.orientation.w = math.cos(odometry.yaw / 2.0)
        msg.twist.twist.linear.x, msg.twist.twist.linear.y = odometry.twist.vx, odometry.twist.vy
        msg.twist.twist.angular.z = odometry.twist.omega
        self.odom_pub.publish(msg)

    def _report_clamps(self, clamped: dict[str, tuple[float, float]]) -> None:
        for joint, (asked, sent) in clamped.items():
            if joint not in self._clamp_reported:
                self.get_logger().warning(
                    f"{joint}: feedforward {asked:.2f} Nm beyond the torque limit, sent {sent:.2f}")
        self._clamp_reported = set(clamped)


def _diagnostic(name: str, level: bytes, message: str, values: dict[str, str]) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id="r1",
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def _pose_stamped(pose: np.ndarray, frame: str, stamp: float) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = codec.seconds_to_stamp(stamp)
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in pose[:3, 3])
    quaternion = pin.Quaternion(pose[:3, :3])
    msg.pose.orientation.x, msg.pose.orientation.y = quaternion.x, quaternion.y
    msg.pose.orientation.z, msg.pose.orientation.w = quaternion.z, quaternion.w
    return msg
