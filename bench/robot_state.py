"""What the robot state topics cost: the loop thread's snapshot per tick, and the executor's /joint_states and /tf
publication (r1_wbc/ros/robot_state.py), beside a baseline from the same run: publishing one prebuilt JointState.

    .venv/bin/python bench/robot_state.py [--count N]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from r1_wbc.base.odometry import Odometry  # noqa: E402
from r1_wbc.control.state import ChassisFeedback, JointFeedback, RobotState  # noqa: E402
from r1_wbc.robot.config import load_config  # noqa: E402
from r1_wbc.robot.model import MOTOR_GROUPS, RobotModel  # noqa: E402
from r1_wbc.ros.robot_state import RobotStatePublisher  # noqa: E402


def _percentiles(samples: list[float]) -> str:
    p50, p99 = np.percentile(np.array(samples) * 1e6, [50, 99])
    return f"p50 {p50:.1f} µs, p99 {p99:.1f} µs"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000)
    count = parser.parse_args().count
    robot = RobotModel()
    config = load_config(model=robot)
    rclpy.init()
    node = rclpy.create_node("bench_robot_state")
    publisher = RobotStatePublisher(node, robot, config)
    state = RobotState(robot)
    for group in MOTOR_GROUPS:
        n = robot.group_size(group)
        state.update_joints(group, JointFeedback(np.zeros(n), np.zeros(n), np.zeros(n), 1.0), 0.0)
    state.update_stroke("left_gripper", 50.0, 0.0)
    state.update_stroke("right_gripper", 50.0, 0.0)
    odometry = Odometry()
    odometry.integrate(odometry.twist, 1.0)
    take, publish, baseline = [], [], []
    message = JointState(name=list(publisher.tree.moving_names), position=[0.0] * len(publisher.tree.moving_names))
    for i in range(count):
        state.update_chassis(ChassisFeedback(np.zeros(3), np.full(3, 0.1), 1.0 + 0.002 * i), 0.0)
        start = time.perf_counter()
        publisher.take(state, odometry, 1.0 + 0.005 * i)
        take.append(time.perf_counter() - start)
        start = time.perf_counter()
        publisher._publish()  # /joint_states every call, /tf every other (the default 100 and 50 Hz)
        publish.append(time.perf_counter() - start)
        start = time.perf_counter()
        publisher.joint_state_pub.publish(message)
        baseline.append(time.perf_counter() - start)
    print(f"{count} ticks: snapshot (loop thread) {_percentiles(take)}")
    print(f"publication (executor; /joint_states each, /tf every other): {_percentiles(publish)}")
    print(f"baseline, one prebuilt JointState published: {_percentiles(baseline)}")
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
