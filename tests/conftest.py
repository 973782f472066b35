"""Test-wide ROS 2 settings: Fast DDS over loopback UDP only, and a ROS domain of this run's own.

Set before rclpy is imported anywhere, so that every node of this run, and every process it starts, stays on
this machine and does not hear other runs. No shared memory: the tests kill and restart processes beside running
peers, and Fast DDS 2.14's shared-memory transport can leave a process so restarted (or a later one given the
killed one's port) matched but without data for good (eProsima/Fast-DDS#5053; seen in CI: a planner and a second
controller started late in a module never heard the others). ``configs/fastdds_loopback_udp.xml`` says how.
"""

from __future__ import annotations

import os
from pathlib import Path

# SYSTEM_DEFAULT: rmw_fastrtps then keeps the profile's transports (LOCALHOST would install shared memory itself).
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(Path(__file__).parents[1] / "configs" / "fastdds_loopback_udp.xml")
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
