"""The simulated R1 on the driver's topics: ``r1-wbc sim``.

Runs :class:`r1_wbc.sim.plant.R1Plant` in real time in its own thread and speaks the driver's side of
``INTERFACE.md`` section 1 through its own message handling (:mod:`r1_wbc.sim.driver_messages`): it subscribes to
``/motion_control/*`` and publishes every ``/hdas/feedback_*`` topic, both IMUs, ``/hdas/bms`` and
``/controller``, as ``configs/sim.yaml`` says (``publish``): rates per topic group or per topic, reliable or
best-effort QoS, a clock offset on every stamp, topics the driver does not publish, "disabled" status entries
until a group's first command, delay and noise. Its test and demo API (services under ``/sim/``, not part of the
driver):

- ``/sim/apply_wrench`` (r1_wbc_msgs/ApplyWrench): push a link for a duration;
- ``/sim/inject_error`` (r1_wbc_msgs/InjectError): report an error code in a group's status (0 clears);
- ``/sim/set_feedback`` (r1_wbc_msgs/SetFeedback): stop, resume or delay one feedback topic;
- ``/sim/remote_control`` (std_srvs/SetBool): ``/controller`` mode 2 (true) or 5 (false); in mode 2 the host's
  chassis commands are executed (the driver only reports the sticks) unless ``chassis.remote_ignores_host``;
- ``/sim/set_sticks`` (r1_wbc_msgs/SetSticks): the stick axes ``/controller`` reports (−1..1; centred at start);
- ``/sim/set_battery`` (r1_wbc_msgs/SetBattery): the battery's state of charge (%); it drains on from there.

The true base pose is published on ``/sim/base_pose`` (geometry_msgs/PoseStamped, frame ``odom``, reliable, stamped
on this machine's clock without the driver's offset) and on ``/tf`` as ``odom → sim_true_base_link``, so that RViz
and Foxglove show it beside the controller's odometry (``odom → base_link``).
"""

from __future__ import annotations

import dataclasses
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
from r1_wbc_msgs.srv import ApplyWrench, InjectError, SetBattery, SetFeedback, SetSticks
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float32
from std_srvs.srv import SetBool
from tf2_msgs.msg import TFMessage

from r1_wbc.robot.config import R1Config
from r1_wbc.robot.driver_errors import DRIVER_ERRORS
from r1_wbc.robot.model import GROUP_JOINTS
from r1_wbc.sim import driver_messages as messages
from r1_wbc.sim.config import DRIVER_GROUPS, FEEDBACK_KEYS, SimConfig
from r1_wbc.sim.driver_messages import CommandRejected
from r1_wbc.sim.driver_values import JointReadings, ModuleTargets
from r1_wbc.sim.plant import R1Plant

DISABLED = 1  # FeedbackStatusDetail.error_code: "disabled"
QUEUE_DEPTH = 10
COMMAND_DEPTH = 100  # commands kept per topic between two cycles: 0.5 s of a 200 Hz controller's
# A real driver reports the present. The simulation catches up a lag of up to MAX_LAG by stepping the physics
# faster (publishing what it owes); beyond it (a stalled machine) it drops the lost time down to CATCH_UP (s). (It
# used to drop it down to 200 ms: a sim that could then only just keep up stamped everything 0.2 s late for good.)
MAX_LAG = 0.2
CATCH_UP = 0.005
BASE_POSE = "base_pose"  # /sim/base_pose, scheduled beside the feedback keys
RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
MESSAGE_TYPES = {"imu_chassis": Imu, "imu_torso": Imu, "bms": Bms, "controller": ControllerSignalStamped}
# Command topics → the driver group they command.
MOTOR_TOPICS = {"control_arm_left": "arm_left", "control_arm_right": "arm_right", "control_torso": "torso"}
STROKE_TOPICS = {"position_control_gripper_left": "gripper_left", "position_control_gripper_right": "gripper_right"}


def _taken_by_the_loop(_msg: Any) -> None:
    """The callback of a command subscription, never called: no executor spins their node (SimNode._take_commands)."""


class SimNode(Node):
    """ROS 2 node that puts the simulated R1 on the driver's topics."""

    def __init__(self, plant: R1Plant, config: R1Config, sim_config: SimConfig) -> None:
        super().__init__("r1_sim")
        self.plant = plant
        self.sim_config = sim_config
        self.options = sim_config.publish
        self.topics = config.topics
        self.lock = threading.Lock()
        self.rng = np.random.default_rng(sim_config.seed)
        self.controller_mode = messages.MODE_HOST
        self.sticks = (0.0, 0.0, 0.0, 0.0)
        self.errors: dict[str, dict[str, int]] = {g: {} for g in DRIVER_GROUPS}  # injected, per driver group
        # Driver groups whose status lists their joints as disabled until their first valid command.
        self.awaiting_command: set[str] = set(DRIVER_GROUPS) if self.options.disabled_until_commanded else set()
        self.stopped: set[str] = set()
        self.delays: dict[str, float] = {}
        self._outbox: list[tuple[float, int, Publisher, Any]] = []
        self._order = itertools.count()
        self._warned: set[str] = set()

        feedback_qos = QoSProfile(depth=QUEUE_DEPTH, reliability=RELIABILITY[self.options.reliability])
        self.pubs: dict[str, Publisher] = {}
        for key in self.options.published():
            msg_type = MESSAGE_TYPES.get(key, FeedbackStatus if key.startswith("feedback_status_") else JointState)
            self.pubs[key] = self.create_publisher(msg_type, self.topics.name(key), feedback_qos)
        self.base_pose_pub = self.create_publisher(PoseStamped, "/sim/base_pose", QUEUE_DEPTH)
        self.base_tf_pub = self.create_publisher(TFMessage, "/tf", 100)

        # Motor, chassis and stroke commands are taken at the start of each cycle of the real-time loop, every one
        # in order of arrival (a driver reads its commands at its own cycle): their subscriptions are on a node
        # no executor spins, so that their 1,000 messages a second do not queue before the services' requests.
        self._commands_node = Node("r1_sim_commands", context=self.context)
        commands = self._commands_node
        self._command_subs = [
            (commands.create_subscription(MotorControl, self.topics.name(key), _taken_by_the_loop, COMMAND_DEPTH),
             lambda msg, g=group, k=key: self._on_motor_command(g, k, msg)) for key, group in MOTOR_TOPICS.items()]
        self._command_subs += [
            (commands.create_subscription(Float32, self.topics.name(key), _taken_by_the_loop, COMMAND_DEPTH),
             lambda msg, g=group, k=key: self._on_stroke(g, k, msg)) for key, group in STROKE_TOPICS.items()]
        self._command_subs.append(
            (commands.create_subscription(MotorControl, self.topics.name("control_chassis"), _taken_by_the_loop,
                                          COMMAND_DEPTH), self._on_chassis_command))
        for key in ("control_gripper_left", "control_gripper_right"):
            self.create_subscription(MotorControl, self.topics.name(key),
                                     lambda msg, k=key: self._warn_once(
                                         k, f"{self.topics.name(k)}: gripper motor commands are not simulated; "
                                            "use position_control_gripper_*"), QUEUE_DEPTH)

        self.create_service(ApplyWrench, "/sim/apply_wrench", self._srv_apply_wrench)
        self.create_service(InjectError, "/sim/inject_error", self._srv_inject_error)
        self.create_service(SetFeedback, "/sim/set_feedback", self._srv_set_feedback)
        self.create_service(SetBool, "/sim/remote_control", self._srv_remote_control)
        self.create_service(SetSticks, "/sim/set_sticks", self._srv_set_sticks)
        self.create_service(SetBattery, "/sim/set_battery", self._srv_set_battery)

        self._running = True
        self._thread = threading.Thread(target=self._run, name="r1_sim_physics", daemon=True)

    def start(self) -> None:
        self._thread.start()
        publish = self.options
        missing = f", not published: {', '.join(publish.missing)}" if publish.missing else ""
        self.get_logger().info(
            f"simulated R1 running: physics step {self.plant.model.opt.timestep * 1e3:g} ms, "
            f"joint feedback at {publish.joint_rate_hz:g} Hz, {publish.reliability} QoS, clock offset "
            f"{publish.clock_offset:g} s{missing}; groups on their stand until commanded"
            + (", reported disabled until then" if publish.disabled_until_commanded else ""))

    def stop(self) -> None:
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def destroy_node(self) -> None:
        self._commands_node.destroy_node()
        super().destroy_node()

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # --- commands ---------------------------------------------------------------------------------------

    def _reject(self, exc: CommandRejected) -> None:
        self.get_logger().error(f"rejected: {exc}", throttle_duration_sec=1.0)

    def _commanded(self, group: str) -> None:
        """A valid command for driver ``group`` arrived (called under the lock)."""
        if group in self.awaiting_command:
            self.awaiting_command.discard(group)
            self.get_logger().info(f"{group}: first command, no longer reported disabled")

    def _on_motor_command(self, group: str, key: str, msg: MotorControl) -> None:
        plant_group = DRIVER_GROUPS[group]
        try:
            target = messages.decode_motor_control(msg, len(GROUP_JOINTS[plant_group]), self.topics.name(key),
                                                   gripper_joint=group != "torso")
        except CommandRejected as exc:
            self._reject(exc)
            return
        with self.lock:
            first = self.plant.on_stand(plant_group)
            self.plant.set_motor_command(plant_group, target)
            self._commanded(group)
        if first:
            self.get_logger().info(f"{plant_group}: first command received, off the stand")

    def _on_stroke(self, group: str, key: str, msg: Float32) -> None:
        try:
            stroke = messages.decode_stroke(msg, self.topics.name(key))
        except CommandRejected as exc:
            self._reject(exc)
            return
        with self.lock:
            self.plant.set_stroke_target(DRIVER_GROUPS[group], stroke)
            self._commanded(group)

    def _on_chassis_command(self, msg: MotorControl) -> None:
        if self.controller_mode == messages.MODE_REMOTE and self.sim_config.chassis.remote_ignores_host:
            self._warn_once("chassis_remote", "chassis commands from the host are ignored in remote-control mode")
            return
        try:
            targets = messages.decode_chassis_control(msg, self.topics.name("control_chassis"))
        except CommandRejected as exc:
            self._reject(exc)
            return
        with self.lock:
            self.plant.set_chassis_command(targets)
            self._commanded("chassis")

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
        if request.group not in DRIVER_GROUPS:
            response.success = False
            response.message = f"unknown group {request.group!r}; groups: {', '.join(DRIVER_GROUPS)}"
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
        if request.topic not in self.pubs:
            response.success = False
            response.message = f"{request.topic} is not published by this driver (publish.missing)"
            return response
        if not (math.isfinite(request.delay) and 0.0 <= request.delay <= 5.0):
            response.success, response.message = False, f"delay {request.delay} s is outside [0, 5] s"
            return response
        with self.lock:
            (self.stopped.discard if request.enabled else self.stopped.add)(request.topic)
            self.delays[request.topic] = request.delay
        response.success = True
        response.message = (f"{self.topics.name(request.topic)}: {'on' if request.enabled else 'stopped'}, "
                            f"delay {request.delay:g} s")
        self.get_logger().warning(f"feedback {response.message}")
        return response

    def _srv_remote_control(self, request: SetBool.Request, response: SetBool.Response):
        with self.lock:
            self.controller_mode = messages.MODE_REMOTE if request.data else messages.MODE_HOST
            if request.data and self.sim_config.chassis.remote_ignores_host:
                self.plant.set_chassis_command(ModuleTargets(self.plant.chassis.steering.copy(), np.zeros(3)))
        response.success = True
        response.message = f"/controller mode {self.controller_mode}"
        self.get_logger().info(response.message)
        return response

    def _srv_set_sticks(self, request: SetSticks.Request, response: SetSticks.Response):
        sticks = tuple(float(getattr(request, name)) for name in messages.STICK_FIELDS)
        if not all(math.isfinite(value) for value in sticks):
            response.success, response.message = False, f"stick axes {sticks} must be finite"
            return response
        with self.lock:
            self.sticks = sticks
        response.success = True
        response.message = "/controller sticks " + ", ".join(f"{name} {value:g}" for name, value in
                                                          zip(messages.STICK_FIELDS, sticks))
        self.get_logger().info(response.message)
        return response

    def _srv_set_battery(self, request: SetBattery.Request, response: SetBattery.Response):
        try:
            with self.lock:
                self.plant.set_state_of_charge(request.charge)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message = True, f"battery at {request.charge:g} %"
        self.get_logger().warning(response.message)
        return response

    def _status_joints(self, group: str) -> list[str]:
        plant_group = DRIVER_GROUPS[group]
        if plant_group.endswith("_gripper"):
            return [plant_group]
        return list(GROUP_JOINTS[plant_group])

    def _status_errors(self, group: str) -> dict[str, int]:
        """Error code per joint that driver ``group``'s status lists now: "disabled" for every joint while it
        awaits its first command, then the injected errors (which take precedence)."""
        errors = {joint: DISABLED for joint in self._status_joints(group)} if group in self.awaiting_command else {}
        errors.update(self.errors[group])
        return errors

    # --- the real-time loop -----------------------------------------------------------------------------

    def _run(self) -> None:
        dt = self.plant.model.opt.timestep
        rates = {key: self.options.rate(key) for key in self.pubs}
        rates[BASE_POSE] = self.options.base_pose_rate_hz
        period = 1.0 / max(rates.values())
        start = time.monotonic()
        steps = 0
        next_publish = dict.fromkeys(rates, 0.0)
        while self._running and rclpy.ok(context=self.context):
            due = int((time.monotonic() - start) / dt)
            behind = due - steps
            if behind > int(MAX_LAG / dt):  # a stalled machine: drop the lost time, as a driver measures the present
                self.get_logger().warning(f"simulation {behind * dt * 1e3:.0f} ms behind real time; skipping ahead",
                                          throttle_duration_sec=5.0)
                start += (behind - int(CATCH_UP / dt)) * dt
                behind = int(CATCH_UP / dt)
            self._take_commands()
            with self.lock:
                self.plant.step(max(behind, 0))
                steps += max(behind, 0)
                # Stamps say when the state was true: the ROS time of the physics step, not of the publishing. The
                # ROS clock is read each cycle, as a driver reads its clock: an offset taken once at start stamped
                # everything 15.8 s late after this VM's system clock was stepped, and the watchdog held the stack.
                now = self.get_clock().now().nanoseconds * 1e-9 - (time.monotonic() - (start + steps * dt))
                sim_time = self.plant.time
                for key, rate in rates.items():
                    if sim_time + 1e-9 >= next_publish[key]:
                        # Missed publications are dropped, not caught up, and a state is never published twice:
                        # after a lag the next one waits for the next physics step (scheduling it at ``sim_time``
                        # republished this state on a cycle that stepped nothing, stamped within the float's
                        # resolution of this one).
                        next_publish[key] = max(next_publish[key] + 1.0 / rate, sim_time + dt)
                        if key == BASE_POSE:
                            base = self.plant.base
                            self._queue(self.base_pose_pub, messages.base_pose(base.x, base.y, base.yaw, now))
                            self._queue(self.base_tf_pub, messages.base_transform(base.x, base.y, base.yaw, now))
                        elif key not in self.stopped:
                            self._queue(self.pubs[key], self._message(key, now + self.options.clock_offset),
                                        self.options.delay + self.delays.get(key, 0.0))
            self._flush()
            sleep = start + (steps * dt) + period - time.monotonic()
            if sleep > 0:
                time.sleep(sleep)

    def _take_commands(self) -> None:
        """Every command that arrived since the last cycle, in order per topic (the last valid one wins), taken as
        rclpy's executors take them (``take_message``)."""
        for subscription, handle in self._command_subs:
            while True:
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, False)
                if taken is None:
                    break
                handle(taken[0])

    def _queue(self, publisher: Publisher, msg: Any, delay: float = 0.0) -> None:
        heapq.heappush(self._outbox, (time.monotonic() + delay, next(self._order), publisher, msg))

    def _flush(self) -> None:
        wall = time.monotonic()
        while self._outbox and self._outbox[0][0] <= wall:
            _release, _order, publisher, msg = heapq.heappop(self._outbox)
            publisher.publish(msg)

    def _noisy(self, readings: JointReadings) -> JointReadings:
        publish = self.options
        if publish.position_noise == 0.0 and publish.velocity_noise == 0.0:
            return readings
        return dataclasses.replace(
            readings, position=readings.position + self.rng.normal(0.0, publish.position_noise, readings.position.size),
            velocity=readings.velocity + self.rng.normal(0.0, publish.velocity_noise, readings.velocity.size))

    def _message(self, key: str, stamp: float) -> Any:
        """Feedback message ``key`` of the plant's present state, stamped ``stamp`` (s, the driver's clock)."""
        plant = self.plant
        if key in ("feedback_arm_left", "feedback_arm_right"):
            side = key.rsplit("_", 1)[1]
            readings = self._noisy(plant.joint_feedback(f"{side}_arm", stamp))
            return messages.arm_feedback(readings, plant.stroke_mm[f"{side}_gripper"])
        if key == "feedback_torso":
            return messages.torso_feedback(self._noisy(plant.joint_feedback("torso", stamp)))
        if key == "feedback_chassis":
            return messages.chassis_feedback(plant.chassis_feedback(stamp))
        if key in ("feedback_gripper_left", "feedback_gripper_right"):
            return messages.gripper_feedback(plant.stroke_mm[f"{key.rsplit('_', 1)[1]}_gripper"], stamp)
        if key.startswith("feedback_status_"):
            group = key.removeprefix("feedback_status_")
            return messages.status(group, self._status_errors(group), stamp)
        if key == "imu_chassis":
            base = plant.base_orientation()
            return messages.imu(base, np.array([0.0, 0.0, plant.base.twist[2]]), stamp, "imu_chassis_link",
                                base @ plant.base_acceleration)
        if key == "imu_torso":
            _position, rotation = plant.body_pose("torso_link4")
            world_rotation = plant.base_orientation() @ rotation
            body = plant.model.body("torso_link4").id
            angular = rotation.T @ plant.data.cvel[body][:3] + np.array([0.0, 0.0, plant.base.twist[2]])
            return messages.imu(world_rotation, angular, stamp, "imu_torso_link")
        if key == "bms":
            return messages.bms(plant.battery_voltage(), plant.battery_current(), plant.state_of_charge(), stamp)
        return messages.controller_signal(self.controller_mode, self.sticks, stamp)
