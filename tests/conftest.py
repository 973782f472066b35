"""Test-wide ROS 2 settings: local discovery only and a ROS domain of this run's own.

Set before rclpy is imported anywhere, so that every node of this run, and every process it starts, stays on
this machine and does not hear other runs.
"""

from __future__ import annotations

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Domains 1..100 (0 is the default a person's shell uses); the run's pid keeps concurrent runs apart.
os.environ.setdefault("R1_WBC_TEST_DOMAIN", str(1 + os.getpid() % 100))
os.environ["ROS_DOMAIN_ID"] = os.environ["R1_WBC_TEST_DOMAIN"]

import pytest
import rclpy
from rclpy.context import Context


@pytest.fixture
def ros_context():
    """A fresh rclpy context for one test, shut down afterwards."""
    context = Context()
    rclpy.init(context=context)
    yield context
    context.try_shutdown()
