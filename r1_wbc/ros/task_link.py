"""The task runner's link to a controller over ROS 2 (:class:`r1_wbc.tasks.runner.RobotLink`).

It listens to the driver's feedback (arms, torso, grippers), ``/odom`` and ``/r1_wbc/status``, publishes on the
controller's user topics (``/motion_target/*``, ``/r1_wbc/target_gripper_*``), calls the free-drive and
plan-hands services, the planner's ``/r1_wbc/check_reach`` and, when a simulator is on the graph,
``/sim/apply_wrench``. Only the controller's public interface is used, so a task runs the same against the
simulated R1 and a real one. A node of its own spins in a background thread.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Vector3
from nav_msgs.msg import Odometry
from r1_wbc_msgs.msg import ControllerStatus, GroupStatus
from r1_wbc_msgs.srv import ApplyWrench, CheckReach, PlanHands
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32
from std_srvs.srv import SetBool

from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import ARMS, GROUP_JOINTS, MOTOR_GROUPS, RobotModel
from r1_wbc.ros import codec
from r1_wbc.tasks.runner import Reach

FEEDBACK_KEYS = {"left_arm": "feedback_arm_left", "right_arm": "feedback_arm_right", "torso": "feedback_torso",
                 "left_gripper": "feedback_gripper_left", "right_gripper": "feedback_gripper_right"}
JOINT_TARGET_KEYS = {"left_arm": "target_joint_state_arm_left", "right_arm": "target_joint_state_arm_right",
                     "torso": "target_joint_state_torso"}
SERVICE_TIMEOUT = 5.0  # s
PLAN_HANDS = "/r1_wbc/plan_hands"
CHECK_REACH = "/r1_wbc/check_reach"


class LinkError(RuntimeError):
    """The controller or the driver is not reachable on the ROS graph."""


class RosRobotLink:
    """A :class:`~r1_wbc.tasks.runner.RobotLink` over ROS 2. Use as a context manager (needs ``rclpy.init()``)."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        self.robot = robot
        self.topics = config.topics
        self.lock = threading.Lock()
        self.positions: dict[str, np.ndarray] = {}
        self.strokes: dict[str, float] = {}
        self.pose = np.zeros(3)
        self.twist = np.zeros(3)
        self.controller_status: ControllerStatus | None = None
        self.node = rclpy.create_node("r1_wbc_task")
        name = self.topics.name
        for group, key in FEEDBACK_KEYS.items():
            self.node.create_subscription(JointState, name(key), lambda m, g=group: self._on_feedback(g, m),
                                          qos_profile_sensor_data)  # best-effort: connects to any driver
        self.node.create_subscription(Odometry, name("odom"), self._on_odometry, 10)
        self.node.create_subscription(ControllerStatus, name("status"), self._on_status, 10)
        self.pose_pubs = {arm: self.node.create_publisher(PoseStamped, name(f"target_pose_arm_{side}"), 10)
                          for side, arm in (("left", "left_arm"), ("right", "right_arm"))}
        self.joint_pubs = {group: self.node.create_publisher(JointState, name(key), 10)
                           for group, key in JOINT_TARGET_KEYS.items()}
        self.stroke_pubs = {gripper: self.node.create_publisher(Float32, name(f"target_gripper_{side}"), 10)
                            for side, gripper in (("left", "left_gripper"), ("right", "right_gripper"))}
        self.twist_type = config.topics.chassis_target_type
        self.twist_pub = self.node.create_publisher(codec.chassis_twist_type(self.twist_type),
                                                    name("target_speed_chassis"), 10)
        self.free_drive = {arm: self.node.create_client(SetBool, f"/r1_wbc/free_drive_{arm.split('_')[0]}")
                           for arm in ("left_arm", "right_arm")}
        self.apply_wrench = self.node.create_client(ApplyWrench, "/sim/apply_wrench")
        self.plan_hands_client = self.node.create_client(PlanHands, PLAN_HANDS)
        self.check_reach_client = self.node.create_client(CheckReach, CHECK_REACH)
        # the controller answers within its planning.timeout (then the control loop's tick)
        self.plan_timeout = config.planning.timeout + 2.0 * SERVICE_TIMEOUT
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def __enter__(self) -> RosRobotLink:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._spinning = False
        self._thread.join(timeout=5.0)
        self.executor.remove_node(self.node)
        self.node.destroy_node()

    def _spin(self) -> None:
        while self._spinning and rclpy.ok():
            self.executor.spin_once(timeout_sec=0.05)

    # --- callbacks ----------------------------------------------------------------------------------------

    def _on_feedback(self, group: str, msg: JointState) -> None:
        try:
            if group.endswith("_gripper"):
                value = codec.decode_gripper_feedback(msg)
            elif group == "torso":
                value = codec.decode_torso_feedback(msg).position
            else:
                value = codec.decode_arm_feedback(msg)[0].position
        except ValueError as exc:
            self.node.get_logger().warning(f"{group} feedback ignored: {exc}", throttle_duration_sec=2.0)
            return
        with self.lock:
            if group.endswith("_gripper"):
                self.strokes[group] = value
            else:
                self.positions[group] = value

    def _on_odometry(self, msg: Odometry) -> None:
        q = msg.pose.pose.orientation
        yaw = 2.0 * math.atan2(q.z, q.w)
        with self.lock:
            self.pose = np.array([msg.pose.pose.position.x, msg.pose.pose.position.y, yaw])
            self.twist = np.array([msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z])

    def _on_status(self, msg: ControllerStatus) -> None:
        with self.lock:
            self.controller_status = msg

    def _groups(self) -> dict[str, GroupStatus]:
        """The latest status's groups by name (call with the lock held)."""
        status = self.controller_status
        return {} if status is None else {group.name: group for group in status.groups}

    # --- readiness ----------------------------------------------------------------------------------------

    def missing(self) -> list[str]:
        """What has not been heard from yet: feedback groups, the controller's status, subscribers of targets."""
        with self.lock:
            missing = [FEEDBACK_KEYS[g] for g in FEEDBACK_KEYS if g not in self.positions and g not in self.strokes]
            if self.controller_status is None:
                missing.append("controller status (is r1-wbc run up?)")
            elif not self.controller_status.commanding:
                missing.append("the controller's commands (it waits for feedback from "
                               f"{', '.join(self.controller_status.missing) or 'the driver'})")
        if not missing and self.twist_pub.get_subscription_count() == 0:
            missing.append("a subscriber of the controller's target topics")
        return missing

    def wait_ready(self, timeout: float) -> None:
        """Block until feedback, status and the controller's subscriptions are all seen, or raise LinkError."""
        deadline = time.monotonic() + timeout
        while missing := self.missing():
            if time.monotonic() > deadline:
                raise LinkError(f"not ready after {timeout:g} s: no {', '.join(missing)}")
            time.sleep(0.1)

    # --- RobotLink ------------------------------------------------------------------------------------------

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def configuration(self) -> np.ndarray:
        with self.lock:
            return self.robot.configuration({g: self.positions[g] for g in MOTOR_GROUPS})

    def joint_positions(self, group: str) -> np.ndarray:
        with self.lock:
            return self.positions[group].copy()

    def stroke_mm(self, gripper: str) -> float:
        with self.lock:
            return self.strokes[gripper]

    def odometry(self) -> tuple[np.ndarray, np.ndarray]:
        with self.lock:
            return self.pose.copy(), self.twist.copy()

    def modes(self) -> dict[str, str]:
        with self.lock:
            groups = self._groups()
        return {g: groups[g].mode if g in groups else "" for g in MOTOR_GROUPS}

    def rejections(self) -> tuple[int, str]:
        with self.lock:
            status = self.controller_status
        if status is None:
            return 0, ""
        return status.rejected_count, status.rejected[-1] if status.rejected else ""

    def hand_limitation(self, arm: str) -> str:
        with self.lock:
            groups = self._groups()
        return groups[arm].limited_by if arm in groups else ""

    def send_hand_target(self, arm: str, frame: str, position: np.ndarray, quaternion_xyzw: np.ndarray) -> None:
        msg = _pose_stamped(frame, position, quaternion_xyzw)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pose_pubs[arm].publish(msg)

    def send_joint_target(self, group: str, positions: np.ndarray) -> None:
        msg = JointState(name=list(GROUP_JOINTS[group]), position=[float(v) for v in positions])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.joint_pubs[group].publish(msg)

    def send_stroke(self, gripper: str, stroke_mm: float) -> None:
        self.stroke_pubs[gripper].publish(Float32(data=float(stroke_mm)))

    def send_twist(self, twist: np.ndarray) -> None:
        self.twist_pub.publish(codec.encode_chassis_twist(twist, self.node.get_clock().now().nanoseconds * 1e-9,
                                                          self.twist_type))

    def _call(self, client, request, what: str, timeout: float = SERVICE_TIMEOUT):
        if not client.wait_for_service(timeout_sec=SERVICE_TIMEOUT):
            return None
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise LinkError(f"{what} did not answer within {timeout:g} s")
            time.sleep(0.01)
        return future.result()

    def set_free_drive(self, arm: str, enabled: bool) -> str:
        name = f"/r1_wbc/free_drive_{arm.split('_')[0]}"
        response = self._call(self.free_drive[arm], SetBool.Request(data=enabled), name)
        if response is None:
            return f"{name} is not available"
        return "" if response.success else response.message

    def plan_hands(self, targets: dict[str, tuple[str, np.ndarray, np.ndarray]]) -> str:
        response = self._call(self.plan_hands_client, _with_hands(PlanHands.Request(), targets), PLAN_HANDS,
                              self.plan_timeout)
        if response is None:
            return f"{PLAN_HANDS} is not available (is r1-wbc run up?)"
        return "" if response.success else response.message

    def check_reach(self, targets: dict[str, tuple[str, np.ndarray, np.ndarray]]) -> Reach:
        request = _with_hands(CheckReach.Request(), targets)
        request.fixed_groups = [arm for arm in ARMS if arm not in targets]  # kept where they are, as plan_hands does
        response = self._call(self.check_reach_client, request, CHECK_REACH, self.plan_timeout)
        if response is None:
            return Reach(False, f"{CHECK_REACH} is not available (is r1-wbc planner up?)")
        displacement = np.asarray(response.base_displacement, dtype=float) if len(response.base_displacement) else None
        return Reach(bool(response.reachable), response.message, displacement)

    def push(self, link: str, force: np.ndarray, duration: float) -> bool:
        if not self.apply_wrench.service_is_ready() and not self.apply_wrench.wait_for_service(timeout_sec=1.0):
            return False
        request = ApplyWrench.Request(link=link, force=Vector3(x=float(force[0]), y=float(force[1]),
                                                               z=float(force[2])), duration=float(duration))
        response = self._call(self.apply_wrench, request, "/sim/apply_wrench")
        if response is None or not response.success:
            raise LinkError(f"/sim/apply_wrench refused: {response.message if response else 'not available'}")
        return True


def _with_hands(request, targets: dict[str, tuple[str, np.ndarray, np.ndarray]]):
    """``request`` (PlanHands or CheckReach) with its ``left`` / ``right`` poses set from ``targets``."""
    for arm, (frame, position, quaternion) in targets.items():
        setattr(request, arm.split("_")[0], _pose_stamped(frame, position, quaternion))
    return request


def _pose_stamped(frame: str, position: np.ndarray, quaternion_xyzw: np.ndarray) -> PoseStamped:
    """A hand target as the controller takes it (quaternion x, y, z, w; all zeros: the position only), unstamped."""
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in quaternion_xyzw)
    return msg
