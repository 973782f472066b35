"""`r1-wbc check` in a real process: reports the environment and the driver topics it sees."""

from __future__ import annotations

import subprocess
import sys
import time

import rclpy
from sensor_msgs.msg import JointState


def test_check_reports_model_config_and_seen_topics(ros_context):
    node = rclpy.create_node("fake_driver_topic", context=ros_context)
    node.create_publisher(JointState, "/hdas/feedback_torso", 10)
    time.sleep(0.5)
    result = subprocess.run([sys.executable, "-m", "r1_wbc.ros.cli", "check", "--wait", "5"],
                            capture_output=True, text=True, timeout=60)
    node.destroy_node()
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert "hdas_msg    ok" in out
    assert "26 joints, total mass 102.15 kg" in out
    assert "control rate 200 Hz" in out
    assert "RMW         rmw_fastrtps_cpp" in out
    assert "  + /hdas/feedback_torso" in out
    assert "  - /hdas/feedback_arm_left" in out


def test_check_fails_on_a_bad_config(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("control_rate_hz: 0\n")
    result = subprocess.run([sys.executable, "-m", "r1_wbc.ros.cli", "check", "--config", str(bad), "--wait", "0"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert f"{bad}: control_rate_hz: Input should be greater than or equal to 10" in result.stdout
