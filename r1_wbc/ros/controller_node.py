"""The controller on ROS 2: ``r1-wbc run``.

Subscribes to the driver's feedback, waits (saying so) until every group has reported, then runs
:class:`r1_wbc.controller.WholeBodyController` at the configured rate and publishes
``/motion_control/control_{arm_left,arm_right,torso}`` and the grippers' position commands.

Services (std_srvs/SetBool): ``/r1_wbc/free_drive_left`` and ``/r1_wbc/free_drive_right`` (true: free-drive,
false: hold where the arm is). Parameters ``payload_{left,right}_mass`` (kg) and ``payload_{left,right}_com``
(m, gripper frame) change the hand payloads while running.
"""

from __future__ import annotations

import time

from hdas_msg.msg import MotorControl
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32
from std_srvs.srv import SetBool

from r1_wbc.config import R1Config
from r1_wbc.controller import Mode, WholeBodyController
from r1_wbc.dynamics import Payload
from r1_wbc.model import RobotModel
from r1_wbc.ros import codec
from r1_wbc.state import RobotState

ARM_TOPICS = {"left_arm": ("feedback_arm_left", "control_arm_left"),
              "right_arm": ("feedback_arm_right", "control_arm_right")}
GRIPPER_TOPICS = {"left_gripper": ("feedback_gripper_left", "position_control_gripper_left"),
                  "right_gripper": ("feedback_gripper_right", "position_control_gripper_right")}
SIDES = {"left": "left_arm", "right": "right_arm"}


class ControllerNode(Node):
    """ROS 2 adapter of the whole-body controller."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        super().__init__("r1_wbc")
        self.config = config
        self.topics = config.topics
        self.state = RobotState(robot)
        self.controller = WholeBodyController(robot, config)
        self.stroke_hold: dict[str, float] = {}
        self._last_wait_log = 0.0
        self._clamp_reported: set[str] = set()

        for group, (feedback, _command) in ARM_TOPICS.items():
            self.create_subscription(JointState, self.topics.name(feedback),
                                     lambda msg, g=group, k=feedback: self._on_arm(g, k, msg), 10)
        self.create_subscription(JointState, self.topics.name("feedback_torso"), self._on_torso, 10)
        for gripper, (feedback, _command) in GRIPPER_TOPICS.items():
            self.create_subscription(JointState, self.topics.name(feedback),
                                     lambda msg, g=gripper, k=feedback: self._on_gripper(g, k, msg), 10)
        self.create_subscription(JointState, self.topics.name("feedback_chassis"), self._on_chassis, 10)

        self.motor_pubs = {group: self.create_publisher(MotorControl, self.topics.name(command), 10)
                           for group, (_feedback, command) in ARM_TOPICS.items()}
        self.motor_pubs["torso"] = self.create_publisher(MotorControl, self.topics.name("control_torso"), 10)
        self.stroke_pubs = {gripper: self.create_publisher(Float32, self.topics.name(command), 10)
                            for gripper, (_feedback, command) in GRIPPER_TOPICS.items()}

        for side, arm in SIDES.items():
            self.create_service(SetBool, f"/r1_wbc/free_drive_{side}",
                                lambda request, response, a=arm: self._srv_free_drive(a, request, response))
            payload = config.payloads[arm]
            self.declare_parameter(f"payload_{side}_mass", float(payload.mass))
            self.declare_parameter(f"payload_{side}_com", [float(c) for c in payload.com])
        self.add_on_set_parameters_callback(self._on_parameters)

        self.timer = self.create_timer(1.0 / config.control_rate_hz, self._tick)
        self.get_logger().info(f"controller at {config.control_rate_hz:g} Hz; waiting for driver feedback")

    # --- feedback ---------------------------------------------------------------------------------------

    def _decode(self, decoder, key: str, msg: JointState):
        try:
            return decoder(msg, self.topics.name(key))
        except codec.CodecError as exc:
            self.get_logger().error(f"rejected feedback: {exc}", throttle_duration_sec=1.0)
            return None

    def _on_arm(self, group: str, key: str, msg: JointState) -> None:
        decoded = self._decode(codec.decode_arm_feedback, key, msg)
        if decoded is not None:
            self.state.update_joints(group, decoded[0])

    def _on_torso(self, msg: JointState) -> None:
        feedback = self._decode(codec.decode_torso_feedback, "feedback_torso", msg)
        if feedback is not None:
            self.state.update_joints("torso", feedback)

    def _on_gripper(self, gripper: str, key: str, msg: JointState) -> None:
        stroke = self._decode(codec.decode_gripper_feedback, key, msg)
        if stroke is not None:
            self.state.update_stroke(gripper, stroke, codec.stamp_to_seconds(msg.header.stamp))

    def _on_chassis(self, msg: JointState) -> None:
        feedback = self._decode(codec.decode_chassis_feedback, "feedback_chassis", msg)
        if feedback is not None:
            self.state.update_chassis(feedback)

    # --- modes and parameters ---------------------------------------------------------------------------

    def _srv_free_drive(self, arm: str, request: SetBool.Request, response: SetBool.Response):
        if not self.controller.started:
            response.success, response.message = False, "not commanding yet: waiting for driver feedback"
            return response
        self.state.assemble()
        response.message = self.controller.set_mode(arm, Mode.FREE_DRIVE if request.data else Mode.HOLD, self.state)
        response.success = True
        self.get_logger().info(response.message)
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
        if not self.controller.started:
            missing = self.state.missing()
            if missing:
                now = time.monotonic()
                if now - self._last_wait_log > 2.0:
                    self._last_wait_log = now
                    self.get_logger().info(f"waiting for feedback from: {', '.join(missing)}")
                return
            self.state.assemble()
            self.controller.start(self.state)
            self.stroke_hold = dict(self.state.stroke_mm)
            self.get_logger().info("feedback from every group: holding the measured pose")
        self.state.assemble()
        result = self.controller.step(self.state)
        stamp = self.get_clock().now().nanoseconds * 1e-9
        for group, command in result.commands.items():
            self.motor_pubs[group].publish(codec.encode_motor_command(command, stamp, name=group))
        for gripper, stroke in self.stroke_hold.items():
            self.stroke_pubs[gripper].publish(codec.encode_stroke(stroke))
        self._report_clamps(result.clamped)

    def _report_clamps(self, clamped: dict[str, tuple[float, float]]) -> None:
        for joint, (asked, sent) in clamped.items():
            if joint not in self._clamp_reported:
                self.get_logger().warning(f"{joint}: feedforward {asked:.2f} Nm beyond the torque limit, sent {sent:.2f}")
        self._clamp_reported = set(clamped)

