"""The simulated R1 on the driver's topics: ``r1-wbc sim``.

Runs :class:`r1_wbc.sim.plant.R1Plant` in real time in its own thread and speaks exactly the driver's side of
``INTERFACE.md`` section 1: it subscribes to ``/motion_control/*`` and publishes every ``/hdas/feedback_*``
topic, both IMUs, ``/hdas/bms`` and ``/controller``, at the rates of ``configs/sim.yaml``, with optional delay
and noise. Its test and demo API (services under ``/sim/``, not part of the driver):

- ``/sim/apply_wrench`` (r1_wbc_msgs/ApplyWrench): push a link for a duration;
- ``/sim/inject_error`` (r1_wbc_msgs/InjectError): report an error code in a group's status (0 clears);
- ``/sim/set_feedback`` (r1_wbc_msgs/SetFeedback): stop, resume or delay one feedback topic;
- ``/sim/remote_control`` (std_srvs/SetBool): ``/controller`` mode 2 (true) or 5 (false).

The true base pose is published on ``/sim/base_pose`` (geometry_msgs/PoseStamped, frame ``odom``).
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from hdas_msg.msg import Bms, ControllerSignalStamped, FeedbackStatus, MotorControl
from r1_wbc_msgs.srv import ApplyWrench, InjectError, SetFeedback
from rclpy.node import Node
from rclpy.publisher import Publisher
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float32
from std_srvs.srv import SetBool

from r1_wbc.control.state import ChassisCommand, StatusReport
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.driver_errors import DRIVER_ERRORS
from r1_wbc.robot.model import GROUP_JOINTS
from r1_wbc.ros import codec
from r1_wbc.sim.config import SimConfig
from r1_wbc.sim.plant import R1Plant

# Driver group names (topic suffixes) → the plant's groups.
STATUS_GROUPS = {"arm_left": "left_arm", "arm_right": "right_arm", "torso": "torso", "chassis": "steering",
                 "gripper_left": "left_gripper", "gripper_right": "right_gripper"}
FEEDBACK_KEYS = ("feedback_arm_left", "feedback_arm_right", "feedback_torso", "feedback_chassis",
                 "feedback_gripper_left", "feedback_gripper_right", "imu_chassis", "imu_torso", "bms", "controller",
                 *(f"feedback_status_{g}" for g in STATUS_GROUPS))


def _quaternion_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, w ≥ 0 branch first)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        return ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s)
    i = int(np.argmax([r[0, 0], r[1, 1], r[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (r[j, i] + r[i, j]) / s
    q[k] = (r[k, i] + r[i, k]) / s
    q[3] = (r[k, j] - r[j, k]) / s
    return (q[0], q[1], q[2], q[3])


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class SimNode(Node):
    """ROS 2 node that puts the simulated R1 on the driver's topics."""

    def __init__(self, plant: R1Plant, config: R1Config, sim_config: SimConfig) -> None:
        super().__init__("r1_sim")
        self.plant = plant
        self.sim_config = sim_config
        self.topics = config.topics
        self.lock = threading.Lock()
        self.rng = np.random.default_rng(sim_config.seed)
        self.controller_mode = codec.MODE_HOST
        self.errors: dict[str, dict[str, int]] = {g: {} for g in STATUS_GROUPS}
        self.disabled: set[str] = set()
        self.delays: dict[str, float] = {}
        self._outbox: list[tuple[float, int, Publisher, Any]] = []
        self._order = itertools.count()
        self._warned: set[str] = set()

        self.pubs: dict[str, Publisher] = {}
        types = {"imu_chassis": Imu, "imu_torso": Imu, "bms": Bms, "controller": ControllerSignalStamped}
        for key in FEEDBACK_KEYS:
            msg_type = types.get(key, FeedbackStatus if key.startswith("feedback_status_") else JointState)
            self.pubs[key] = self.create_publisher(msg_type, self.topics.name(key), 10)
        self.base_pose_pub = self.create_publisher(PoseStamped, "/sim/base_pose", 10)

        for key, group in (("control_arm_left", "left_arm"), ("control_arm_right", "right_arm"),
                           ("control_torso", "torso")):
            self.create_subscription(MotorControl, self.topics.name(key),
                                     lambda msg, g=group, k=key: self._on_motor_command(g, k, msg), 10)
        for key, gripper in (("position_control_gripper_left", "left_gripper"),
                             ("position_control_gripper_right", "right_gripper")):
            self.create_subscription(Float32, self.topics.name(key),
                                     lambda msg, g=gripper, k=key: self._on_stroke(g, k, msg), 10)
        for key in ("control_gripper_left", "control_gripper_right"):
            self.create_subscription(MotorControl, self.topics.name(key),
                                     lambda msg, k=key: self._warn_once(
                                         k, f"{self.topics.name(k)}: gripper motor commands are not simulated; "
                                            "use position_control_gripper_*"), 10)
        self.create_subscription(MotorControl, self.topics.name("control_chassis"), self._on_chassis_command, 10)

        self.create_service(ApplyWrench, "/sim/apply_wrench", self._srv_apply_wrench)
        self.create_service(InjectError, "/sim/inject_error", self._srv_inject_error)
        self.create_service(SetFeedback, "/sim/set_feedback", self._srv_set_feedback)
        self.create_service(SetBool, "/sim/remote_control", self._srv_remote_control)

        self._running = True
        self._thread = threading.Thread(target=self._run, name="r1_sim_physics", daemon=True)

    def start(self) -> None:
        self._thread.start()
        self.get_logger().info(
            f"simulated R1 running: physics step {self.plant.model.opt.timestep * 1e3:g} ms, "
            f"joint feedback at {self.sim_config.publish.joint_rate_hz:g} Hz, groups on their stand until commanded")

    def stop(self) -> None:
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # --- commands ---------------------------------------------------------------------------------------

    def _on_motor_command(self, group: str, key: str, msg: MotorControl) -> None:
        try:
            command = codec.decode_motor_command(msg, len(GROUP_JOINTS[group]), self.topics.name(key),
                                                 optional_extra=1 if group != "torso" else 0)
        except codec.CodecError as exc:
            self.get_logger().error(f"rejected: {exc}", throttle_duration_sec=1.0)
            return
        with self.lock:
            first = self.plant.on_stand(group)
            self.plant.set_motor_command(group, command)
        if first:
            self.get_logger().info(f"{group}: first command received, off the stand")

    def _on_stroke(self, gripper: str, key: str, msg: Float32) -> None:
        try:
            stroke = codec.decode_stroke(msg, self.topics.name(key))
        except codec.CodecError as exc:
            self.get_logger().error(f"rejected: {exc}", throttle_duration_sec=1.0)
            return
        with self.lock:
            self.plant.set_stroke_target(gripper, stroke)

    def _on_chassis_command(self, msg: MotorControl) -> None:
        if self.controller_mode == codec.MODE_REMOTE:
            self._warn_once("chassis_remote", "chassis commands from the host are ignored in remote-control mode")
            return
        try:
            command = codec.decode_chassis_command(msg, self.topics.name("control_chassis"))
        except codec.CodecError as exc:
            self.get_logger().error(f"rejected: {exc}", throttle_duration_sec=1.0)
            return
        with self.lock:
            self.plant.set_chassis_command(command)

    # --- test and demo API ------------------------------------------------------------------------------

    def _srv_apply_wrench(self, request: ApplyWrench.Request, response: ApplyWrench.Response):
        force = np.array([request.force.x, request.force.y, request.force.z])
        torque = np.array([request.torque.x, request.torque.y, request.torque.z])
        try:
            with self.lock:
                self.plant.apply_wrench(request.link, force, torque, request.duration)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.message = f"{request.link}: {force.tolist()} N, {torque.tolist()} Nm for {request.duration:g} s"
        self.get_logger().info(f"external wrench on {response.message}")
        return response

    def _srv_inject_error(self, request: InjectError.Request, response: InjectError.Response):
        if request.group not in STATUS_GROUPS:
            response.success = False
            response.message = f"unknown group {request.group!r}; groups: {', '.join(STATUS_GROUPS)}"
            return response
        joints = self._status_joints(request.group)
        joint = request.joint or joints[0]
        if joint not in joints:
            response.success, response.message = False, f"{joint!r} is not a joint of {request.group}: {joints}"
            return response
        if request.error_code not in DRIVER_ERRORS:  # 0 clears; inject "disabled" as 1
            response.success = False
            response.message = f"unknown error code {request.error_code}; codes: 0..{max(DRIVER_ERRORS)}"
            return response
        with self.lock:
            if request.error_code == 0:
                self.errors[request.group].pop(joint, None)
            else:
                self.errors[request.group][joint] = int(request.error_code)
        response.success = True
        response.message = f"{request.group}/{joint}: error {request.error_code} ({DRIVER_ERRORS[request.error_code]})"
        self.get_logger().warning(f"injected {response.message}")
        return response

    def _srv_set_feedback(self, request: SetFeedback.Request, response: SetFeedback.Response):
        if request.topic not in FEEDBACK_KEYS:
            response.success = False
            response.message = f"unknown topic key {request.topic!r}; keys: {', '.join(FEEDBACK_KEYS)}"
            return response
        if not (math.isfinite(request.delay) and 0.0 <= request.delay <= 5.0):
            response.success, response.message = False, f"delay {request.delay} s is outside [0, 5] s"
            return response
        with self.lock:
            (self.disabled.discard if request.enabled else self.disabled.add)(request.topic)
            self.delays[request.topic] = request.delay
        response.success = True
        response.message = (f"{self.topics.name(request.topic)}: {'on' if request.enabled else 'stopped'}, "
                            f"delay {request.delay:g} s")
        self.get_logger().warning(f"feedback {response.message}")
        return response

    def _srv_remote_control(self, request: SetBool.Request, response: SetBool.Response):
        with self.lock:
            self.controller_mode = codec.MODE_REMOTE if request.data else codec.MODE_HOST
            if request.data:
                self.plant.set_chassis_command(ChassisCommand(self.plant.steering.copy(), np.zeros(3)))
        response.success = True
        response.message = f"/controller mode {self.controller_mode}"
        self.get_logger().info(response.message)
        return response

    def _status_joints(self, group: str) -> list[str]:
        plant_group = STATUS_GROUPS[group]
        if plant_group.endswith("_gripper"):
            return [plant_group]
        return list(GROUP_JOINTS[plant_group])

    # --- the real-time loop -----------------------------------------------------------------------------

    def _run(self) -> None:
        dt = self.plant.model.opt.timestep
        period = 1.0 / self.sim_config.publish.joint_rate_hz
        start = time.monotonic()
        # Stamps say when the state was true: the ROS time of the physics step, not of the publishing.
        ros_offset = self.get_clock().now().nanoseconds * 1e-9 - start
        steps = 0
        next_publish = {key: 0.0 for key in FEEDBACK_KEYS}
        rates = self._rates()
        while self._running and rclpy.ok(context=self.context):
            due = int((time.monotonic() - start) / dt)
            behind = due - steps
            if behind > int(0.2 / dt):  # more than 200 ms behind (a stalled machine): drop the lost time
                self.get_logger().warning(f"simulation {behind * dt * 1e3:.0f} ms behind real time; skipping ahead",
                                          throttle_duration_sec=5.0)
                start += (behind - int(0.2 / dt)) * dt
                behind = int(0.2 / dt)
            with self.lock:
                self.plant.step(max(behind, 0))
                steps += max(behind, 0)
                now = ros_offset + start + steps * dt
                sim_time = self.plant.time
                for key in FEEDBACK_KEYS:
                    if sim_time + 1e-9 >= next_publish[key]:
                        next_publish[key] = max(next_publish[key] + 1.0 / rates[key], sim_time)
                        if key not in self.disabled:
                            self._queue(key, self._message(key, now))
                self._queue_base_pose(now)
            self._flush()
            sleep = start + (steps * dt) + period - time.monotonic()
            if sleep > 0:
                time.sleep(sleep)

    def _rates(self) -> dict[str, float]:
        publish = self.sim_config.publish
        rates = {}
        for key in FEEDBACK_KEYS:
            if key.startswith("feedback_status_"):
                rates[key] = publish.status_rate_hz
            elif key.startswith("imu_"):
                rates[key] = publish.imu_rate_hz
            elif key == "bms":
                rates[key] = publish.bms_rate_hz
            elif key == "controller":
                rates[key] = publish.controller_rate_hz
            else:
                rates[key] = publish.joint_rate_hz
        return rates

    def _queue(self, key: str, msg: Any) -> None:
        delay = self.sim_config.publish.delay + self.delays.get(key, 0.0)
        release = time.monotonic() + delay
        heapq.heappush(self._outbox, (release, next(self._order), self.pubs[key], msg))

    def _queue_base_pose(self, now: float) -> None:
        base = self.plant.base
        msg = PoseStamped()
        msg.header.stamp = codec.seconds_to_stamp(now)
        msg.header.frame_id = "odom"
        msg.pose.position.x, msg.pose.position.y = base.x, base.y
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(base.yaw / 2.0), math.cos(base.yaw / 2.0)
        heapq.heappush(self._outbox, (time.monotonic(), next(self._order), self.base_pose_pub, msg))

    def _flush(self) -> None:
        wall = time.monotonic()
        while self._outbox and self._outbox[0][0] <= wall:
            _release, _order, publisher, msg = heapq.heappop(self._outbox)
            publisher.publish(msg)

    def _noisy(self, feedback):
        publish = self.sim_config.publish
        if publish.position_noise > 0.0:
            feedback.position = feedback.position + self.rng.normal(0.0, publish.position_noise, feedback.position.size)
        if publish.velocity_noise > 0.0:
            feedback.velocity = feedback.velocity + self.rng.normal(0.0, publish.velocity_noise, feedback.velocity.size)
        return feedback

    def _message(self, key: str, now: float) -> Any:
        plant = self.plant
        if key in ("feedback_arm_left", "feedback_arm_right"):
            side = key.rsplit("_", 1)[1]
            feedback = self._noisy(plant.joint_feedback(f"{side}_arm", now))
            return codec.encode_arm_feedback(feedback, plant.stroke_mm[f"{side}_gripper"])
        if key == "feedback_torso":
            return codec.encode_torso_feedback(self._noisy(plant.joint_feedback("torso", now)))
        if key == "feedback_chassis":
            return codec.encode_chassis_feedback(plant.chassis_feedback(now))
        if key in ("feedback_gripper_left", "feedback_gripper_right"):
            return codec.encode_gripper_feedback(plant.stroke_mm[f"{key.rsplit('_', 1)[1]}_gripper"], now)
        if key.startswith("feedback_status_"):
            group = key.removeprefix("feedback_status_")
            return codec.encode_status(StatusReport(group, dict(self.errors[group]), now), DRIVER_ERRORS)
        if key == "imu_chassis":
            return self._imu(_yaw_matrix(plant.base.yaw), np.array([0.0, 0.0, plant.base.twist[2]]), now,
                             "imu_chassis_link")
        if key == "imu_torso":
            _position, rotation = plant.body_pose("torso_link4")
            world_rotation = _yaw_matrix(plant.base.yaw) @ rotation
            body = plant.model.body("torso_link4").id
            angular = rotation.T @ plant.data.cvel[body][:3] + np.array([0.0, 0.0, plant.base.twist[2]])
            return self._imu(world_rotation, angular, now, "imu_torso_link")
        if key == "bms":
            msg = Bms(voltage=plant.battery_voltage(), current=plant.battery_current(),
                      capital=plant.state_of_charge())
            msg.header.stamp = codec.seconds_to_stamp(now)
            return msg
        msg = ControllerSignalStamped()
        msg.header.stamp = codec.seconds_to_stamp(now)
        msg.data.mode = self.controller_mode
        return msg

    @staticmethod
    def _imu(rotation: np.ndarray, angular_velocity: np.ndarray, now: float, frame: str) -> Imu:
        """An IMU at rest on the moving frame: orientation in the world, specific force = −gravity in the sensor."""
        msg = Imu()
        msg.header.stamp = codec.seconds_to_stamp(now)
        msg.header.frame_id = frame
        x, y, z, w = _quaternion_from_matrix(rotation)
        msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = x, y, z, w
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(a) for a in angular_velocity)
        specific_force = rotation.T @ np.array([0.0, 0.0, 9.81])
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (
            float(a) for a in specific_force)
        return msg
