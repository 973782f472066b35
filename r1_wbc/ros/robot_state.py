"""The R1 for ROS 2 tools: ``/joint_states``, ``/robot_description``, ``/tf`` and ``/tf_static`` from the controller
(what robot_state_publisher would give), so that RViz and Foxglove show the robot with no other node.

- ``/joint_states`` (sensor_msgs/JointState, at ``publish.joint_states_rate_hz``): every moving joint of the URDF by
  its name. Torso and arms as fed back (positions, velocities, efforts); each gripper finger at half the fed-back
  stroke (m); the steering angles fed back; each wheel's rotation integrated from its speed, ``θ += v/r·Δt`` with
  ``r = chassis.wheel_radius`` and ``Δt`` the time between chassis feedback stamps (at most :data:`MAX_GAP`). What
  the driver does not report (steering rates, fingers' and wheels' efforts) is 0, as is a gripper or the chassis
  before its first feedback. Nothing is published before torso and arms have reported (a robot drawn at 0 would
  be wrong).
- ``/tf`` (tf2_msgs/TFMessage, at ``publish.tf_rate_hz``, each with a ``/joint_states`` message of the same stamp):
  ``odom → base_link`` from our odometry and the child link of every moving joint in its parent
  (:class:`r1_wbc.robot.kinematic_tree.KinematicTree`).
- ``/tf_static``: the fixed joints; ``/robot_description`` (std_msgs/String): the URDF in use. Both once, reliable
  and transient-local, so that late subscribers (RViz, Foxglove, a recorder started later) get them.

Every message is stamped with the control tick whose state it shows. The loop thread calls :meth:`take` each tick,
which keeps references (feedback objects that the state replaces rather than changes, a copy of the strokes and of
the odometry pose) and the tick's stamp; an executor timer builds and publishes the messages from the latest one,
so that the loop pays for none of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from r1_wbc.base.odometry import Odometry
from r1_wbc.control.state import ChassisFeedback, JointFeedback, RobotState
from r1_wbc.robot.config import PublishConfig, R1Config
from r1_wbc.robot.kinematic_tree import KinematicTree
from r1_wbc.robot.model import BASE_FRAME, GROUP_JOINTS, MOTOR_GROUPS, ODOM_FRAME, RobotModel
from r1_wbc.ros import codec

JOINT_STATES, ROBOT_DESCRIPTION, TF, TF_STATIC = "/joint_states", "/robot_description", "/tf", "/tf_static"
MAX_GAP = 0.1  # s: a longer gap in the chassis feedback is not integrated as wheel rotation
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)  # robot_state_publisher's


@dataclass(frozen=True)
class Snapshot:
    """What one control tick saw: its stamp (s, ROS time), the latest feedback per motor group, the gripper strokes
    (mm), the chassis feedback and the odometry pose ``(x, y, yaw)`` (m, rad; None before the first sample)."""

    stamp: float
    joints: dict[str, JointFeedback]
    stroke_mm: dict[str, float]
    chassis: ChassisFeedback | None
    odometry: tuple[float, float, float] | None


class RobotStatePublisher:
    """Publishes the robot state topics of ``robot`` on ``node`` (see the module docstring)."""

    def __init__(self, node: Node, robot: RobotModel, config: R1Config) -> None:
        self.node = node
        self.tree = KinematicTree.from_urdf(robot.urdf_path)
        names = self.tree.moving_names
        self._index = {group: np.array([names.index(joint) for joint in joints])
                       for group, joints in GROUP_JOINTS.items()}
        self.wheel_radius = config.chassis.wheel_radius
        self._latest: Snapshot | None = None  # written by the loop thread, read by the timer
        self._sent: Snapshot | None = None
        self._wheel_angles = np.zeros(len(GROUP_JOINTS["wheels"]))
        self._wheels_from: ChassisFeedback | None = None
        self._rates = self._applied = config.publish  # _rates: written by a parameter change, taken by the timer
        self._tf_credit = 1.0  # /tf goes with a /joint_states message whenever a whole credit has accumulated

        self.joint_state_pub = node.create_publisher(JointState, JOINT_STATES, 10)
        self.tf_pub = node.create_publisher(TFMessage, TF, TF_QOS)
        self.static_pub = node.create_publisher(TFMessage, TF_STATIC, LATCHED)
        self.description_pub = node.create_publisher(String, ROBOT_DESCRIPTION, LATCHED)
        # The two 100 and 50 Hz messages are written straight to their serialized form (rclpy's message objects
        # cost the executor thread most of its time here); /tf with odometry and without (before its first pose).
        self._joint_state = codec.JointStateWriter(names)
        links = [(joint.parent, joint.child) for joint in self.tree.moving]
        self._links = codec.TransformsWriter(links)
        self._links_and_odom = codec.TransformsWriter([(ODOM_FRAME, BASE_FRAME), *links])
        fixed = self.tree.fixed_transforms()
        static = codec.TransformsWriter(list(zip(fixed.parents, fixed.children)))
        self.static_pub.publish(static.serialize(node.get_clock().now().nanoseconds * 1e-9,
                                                 fixed.translations.tolist(), fixed.rotations.tolist()))
        self.description_pub.publish(String(data=Path(robot.urdf_path).read_text()))
        self._timer = node.create_timer(1.0 / config.publish.joint_states_rate_hz, self._publish)

    # --- the loop thread ----------------------------------------------------------------------------------

    def take(self, state: RobotState, odometry: Odometry, stamp: float) -> Snapshot:
        """Keep (and return) what the tick stamped ``stamp`` (s, ROS time) saw, for the next publication."""
        pose = (odometry.x, odometry.y, odometry.yaw) if odometry.stamp is not None else None
        self._latest = snapshot = Snapshot(stamp, dict(state.joints), dict(state.stroke_mm), state.chassis, pose)
        return snapshot

    # --- the executor thread ------------------------------------------------------------------------------

    def set_rates(self, publish: PublishConfig) -> None:
        """New rates of /joint_states and /tf (a validated configuration), taken by the next publication."""
        self._rates = publish

    def _take_rates(self) -> None:
        rates, self._applied = self._rates, self._rates
        period_ns = round(1e9 / rates.joint_states_rate_hz)
        if self._timer.timer_period_ns != period_ns:
            self._timer.timer_period_ns = period_ns

    def joint_values(self, snapshot: Snapshot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and efforts of every moving joint (``tree.moving_names`` order) in ``snapshot``."""
        n = len(self.tree.moving_names)
        position, velocity, effort = np.zeros(n), np.zeros(n), np.zeros(n)
        for group in MOTOR_GROUPS:
            feedback = snapshot.joints.get(group)
            if feedback is not None:
                index = self._index[group]
                position[index], velocity[index] = feedback.position, feedback.velocity
                if len(feedback.effort) == len(index):
                    effort[index] = feedback.effort
        for gripper, stroke in snapshot.stroke_mm.items():
            position[self._index[gripper]] = stroke / 2000.0
        chassis = snapshot.chassis
        if chassis is not None:
            position[self._index["steering"]] = chassis.steering
            speed = chassis.wheel_speed / self.wheel_radius
            if chassis is not self._wheels_from:
                if self._wheels_from is not None:
                    self._wheel_angles += speed * min(max(chassis.stamp - self._wheels_from.stamp, 0.0), MAX_GAP)
                self._wheels_from = chassis
            position[self._index["wheels"]] = self._wheel_angles
            velocity[self._index["wheels"]] = speed
        return position, velocity, effort

    def _publish(self) -> None:
        """/joint_states of the latest snapshot not sent yet (once torso and arms have reported), and /tf with it
        when its rate's share is due."""
        if self._rates is not self._applied:
            self._take_rates()
        snapshot = self._latest
        if snapshot is None or snapshot is self._sent or len(snapshot.joints) < len(MOTOR_GROUPS):
            return
        self._sent = snapshot
        position, velocity, effort = self.joint_values(snapshot)
        self.joint_state_pub.publish(self._joint_state.serialize(snapshot.stamp, position, velocity, effort))
        self._tf_credit += self._applied.tf_rate_hz / self._applied.joint_states_rate_hz
        if self._tf_credit < 1.0:
            return
        self._tf_credit -= 1.0
        links = self.tree.moving_transforms(position)
        translations, rotations = links.translations.tolist(), links.rotations.tolist()
        if snapshot.odometry is None:
            self.tf_pub.publish(self._links.serialize(snapshot.stamp, translations, rotations))
            return
        x, y, yaw = snapshot.odometry
        self.tf_pub.publish(self._links_and_odom.serialize(snapshot.stamp, [(x, y, 0.0), *translations],
                                                           [(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
                                                            *rotations]))
