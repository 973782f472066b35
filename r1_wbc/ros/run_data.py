"""The series of a run (:class:`r1_wbc.tasks.report.RunSeries`) decoded from its MCAP recording.

Hand errors are computed here as the controller sees them: a pose target is tracked in ``base_link`` or
``torso_link4``, a target in another frame fixed in ``base_link`` at the configuration measured when it arrived
(:func:`r1_wbc.control.commands.pose_target`), and the error is the distance of the gripper link (forward
kinematics of the fed-back joints) to it while the controller reports the target active.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from hdas_msg.msg import MotorControl
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from r1_wbc_msgs.msg import ControllerStatus
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from r1_wbc.control.commands import CommandError, in_base, pose_target
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import ARMS, GRIPPER_FRAMES, MOTOR_GROUPS, RobotModel
from r1_wbc.ros import codec
from r1_wbc.tasks.report import LOOP_FIELDS, RunSeries, Series

DECIMATION = 4  # keep every 4th sample of the 200 Hz streams (50 Hz is plenty for a figure)


def read_run(path: Path, robot: RobotModel, config: R1Config, t0_ns: int) -> RunSeries:
    """Decode the recording at ``path``; times are seconds after ``t0_ns`` (wall clock, ns)."""
    name = config.topics.name
    feedback = {name("feedback_torso"): "torso", name("feedback_arm_left"): "left_arm",
                name("feedback_arm_right"): "right_arm"}
    commands = {name("control_torso"): "torso", name("control_arm_left"): "left_arm",
                name("control_arm_right"): "right_arm"}
    targets = {name("target_pose_arm_left"): "left_arm", name("target_pose_arm_right"): "right_arm"}
    twist_types = {name("target_speed_chassis"): codec.chassis_twist_type(config.topics.chassis_target_type),
                   name("cmd_vel"): Twist}
    twist_topics = set(twist_types)
    odom, status = name("odom"), name("status")
    limits = {group: np.asarray(config.group(group).torque) for group in MOTOR_GROUPS}
    t0 = t0_ns * 1e-9

    positions: dict[str, np.ndarray] = {}
    active = {arm: False for arm in ARMS}
    target: dict[str, np.ndarray | None] = {arm: None for arm in ARMS}
    hand_error: dict[str, list] = {arm: [] for arm in ARMS}
    torque: dict[str, list] = {group: [] for group in MOTOR_GROUPS}
    twist_command: list = []
    twist_measured: list = []
    loop: list = []
    counters: dict[str, int] = {}

    def keep(topic: str) -> bool:
        counters[topic] = counters.get(topic, 0) + 1
        return counters[topic] % DECIMATION == 1

    topics = [*feedback, *commands, *targets, *twist_topics, odom, status]
    with open(path, "rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages(topics=topics, log_time_order=True):
            t, topic = message.log_time * 1e-9, channel.topic
            if topic in feedback:
                msg = deserialize_message(message.data, JointState)
                n = 4 if feedback[topic] == "torso" else 6
                positions[feedback[topic]] = np.asarray(msg.position[:n], dtype=float)
                if feedback[topic] == "torso" and len(positions) == 3 and keep(topic):
                    q = robot.configuration(positions)
                    for arm in ARMS:
                        error = np.nan  # no active target: a gap in the plot
                        if active[arm] and target[arm] is not None:
                            error = np.linalg.norm(robot.frame_pose(q, GRIPPER_FRAMES[arm]).translation
                                                   - in_base(robot, q, target[arm])[:3, 3])
                        hand_error[arm].append((t, [error]))
            elif topic in commands:
                if keep(topic):
                    msg = deserialize_message(message.data, MotorControl)
                    group = commands[topic]
                    share = np.max(np.abs(np.asarray(msg.t_ff, dtype=float)) / limits[group])
                    torque[group].append((t, [share]))
            elif topic in targets:
                msg = deserialize_message(message.data, PoseStamped)
                if len(positions) == 3:
                    p, o = msg.pose.position, msg.pose.orientation
                    try:
                        target[targets[topic]] = pose_target(robot, robot.configuration(positions), targets[topic],
                                                             msg.header.frame_id, np.array([p.x, p.y, p.z]),
                                                             np.array([o.x, o.y, o.z, o.w]))
                    except CommandError:
                        pass  # the controller rejected it too: the previous target stays
            elif topic in twist_topics:
                msg = deserialize_message(message.data, twist_types[topic])
                msg = msg.twist if isinstance(msg, TwistStamped) else msg
                twist_command.append((t, [msg.linear.x, msg.linear.y, msg.angular.z]))
            elif topic == odom:
                if keep(topic):
                    msg = deserialize_message(message.data, Odometry)
                    tw = msg.twist.twist
                    twist_measured.append((t, [tw.linear.x, tw.linear.y, tw.angular.z]))
            else:
                msg = deserialize_message(message.data, ControllerStatus)
                for group in msg.groups:
                    if group.name in ARMS:
                        active[group.name] = group.has_target
                if msg.commanding:
                    loop.append((t, [float(getattr(msg.loop, key)) for key in LOOP_FIELDS]))
    return RunSeries(hand_error={arm: Series.of(s, t0) for arm, s in hand_error.items()},
                     torque_share={group: Series.of(s, t0) for group, s in torque.items()},
                     twist_command=Series.of(_with_timeouts(twist_command, config.chassis.command_timeout), t0),
                     twist_measured=Series.of(twist_measured, t0), loop=Series.of(loop, t0),
                     control_period_s=1.0 / config.control_rate_hz)


def _with_timeouts(commands: list[tuple[float, list[float]]], timeout: float) -> list[tuple[float, list[float]]]:
    """The twist commands with a zero inserted ``timeout`` seconds after each one that was not followed in time
    (the controller stops the base then)."""
    result = []
    for i, (t, twist) in enumerate(commands):
        result.append((t, twist))
        following = commands[i + 1][0] if i + 1 < len(commands) else np.inf
        if following - t > timeout and any(twist):
            result.append((t + timeout, [0.0, 0.0, 0.0]))
    return result
