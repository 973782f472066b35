"""``r1-wbc demo`` end to end: real processes, real ROS 2, the simulated R1; its run folder and its exit codes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from r1_wbc.records.recording import census
from r1_wbc.robot.config import DEFAULT_CONFIG, SIM_HOST_CONFIG, load_config, read_yaml
from r1_wbc.sim.config import DEFAULT_SIM_CONFIG

DRIVER_FEEDBACK = ["/hdas/feedback_arm_left", "/hdas/feedback_arm_right", "/hdas/feedback_torso",
                   "/hdas/feedback_chassis", "/hdas/feedback_gripper_left", "/hdas/feedback_gripper_right"]
CONTROLLER_COMMANDS = ["/motion_control/control_arm_left", "/motion_control/control_arm_right",
                       "/motion_control/control_torso", "/motion_control/control_chassis"]


def _demo(tmp_path: Path, *args: str, timeout: float = 600.0) -> tuple[subprocess.CompletedProcess, Path]:
    runs = tmp_path / "runs"
    result = subprocess.run([sys.executable, "-m", "r1_wbc.ros.cli", "demo", "--runs-dir", str(runs), *args],
                            capture_output=True, text=True, timeout=timeout, env=dict(os.environ))
    folders = sorted(runs.iterdir()) if runs.exists() else []
    assert len(folders) == 1, f"expected one run folder, found {folders}\n{result.stdout}\n{result.stderr}"
    return result, folders[0]


def _rates(path: Path, topics: list[str]) -> dict[str, float]:
    found = census(path)
    missing = [t for t in topics if t not in found]
    assert not missing, f"not recorded: {missing}; recorded: {sorted(found)}"
    return {t: found[t].rate_hz for t in topics}


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("demo")
    return _demo(tmp_path)


def test_the_demo_passes_every_step(demo_run):
    result, folder = demo_run
    assert result.returncode == 0, f"{result.stdout[-6000:]}\n{result.stderr[-3000:]}"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["passed"] and summary["outcome"] == "passed"
    assert len(summary["steps"]) == summary["steps_total"] >= 10
    for step in summary["steps"]:
        assert step["passed"], step
        if step["kind"] in ("move_hands", "move_joints", "gripper", "hold"):
            assert step["error"] <= step["tolerance"], step
    # The printed table: one row per step and the loop's timing.
    for step in summary["steps"]:
        assert step["name"] in result.stdout
    assert "controller loop:" in result.stdout and "missed deadlines" in result.stdout
    loop = summary["loop"]
    assert loop["ticks"] > 0 and loop["rate_hz"] > 0 and loop["tick_p99_s"] > 0
    # Its processes ran with the safety timing of configs/sim_host.yaml over configs/r1.yaml, kept in the folder.
    ran_with = load_config(folder / "config.yaml")
    for key, value in read_yaml(SIM_HOST_CONFIG)["safety"].items():
        assert getattr(ran_with.safety, key) == value, key
    assert ran_with.control_rate_hz == load_config(DEFAULT_CONFIG).control_rate_hz
    assert str(SIM_HOST_CONFIG) in result.stdout


def test_the_recording_holds_the_driver_topics_at_their_rates(demo_run):
    _result, folder = demo_run
    recording = folder / "recording.mcap"
    sim = yaml.safe_load(DEFAULT_SIM_CONFIG.read_text())["publish"]
    control_rate = yaml.safe_load(DEFAULT_CONFIG.read_text())["control_rate_hz"]
    # A shared 2-core machine runs sim, controller, recorder and test together, and a stalled simulator publishes
    # less (it reports the present, as a driver does: 148 Hz of 500 in one CI run). So here the driver's topics
    # are checked to be there and not above their rate (a wrong or a second publisher); that the recorder keeps
    # every message of a 500 Hz topic is checked in-process, where nothing stalls (tests/test_recorder.py).
    for topic, rate in _rates(recording, DRIVER_FEEDBACK).items():
        assert 0.0 < rate <= 1.3 * sim["joint_rate_hz"], (topic, rate)
    for topic, rate in _rates(recording, CONTROLLER_COMMANDS).items():
        assert 0.5 * control_rate <= rate <= 1.3 * control_rate, (topic, rate)
    for topic, rate in _rates(recording, ["/hdas/feedback_status_arm_left", "/r1_wbc/status"]).items():
        assert 5.0 <= rate <= 13.0, (topic, rate)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["recording"]["/hdas/feedback_torso"]["messages"] > 1000
    # Readable by an independent decoder, with the values the controller sent.
    with open(recording, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, _channel, _message, msg in reader.iter_decoded_messages(topics=["/motion_control/control_torso"]):
            assert len(msg.p_des) == 4 and len(msg.t_ff) == 4 and msg.kp[0] > 0
            break
        else:
            pytest.fail("no torso command decoded")


def test_the_figure_is_written(demo_run):
    _result, folder = demo_run
    png = (folder / "figure.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert width >= 800 and height >= 800 and len(png) > 50_000  # four filled panels, not an empty canvas


def test_a_failing_step_exits_non_zero_naming_the_step(tmp_path):
    task = tmp_path / "unreachable.yaml"
    task.write_text(yaml.safe_dump({"name": "unreachable", "steps": [
        {"gripper": {"name": "open", "left": 50}},
        {"move_hands": {"name": "far away", "frame": "base_link", "left": {"position": [2.0, 0.0, 0.5]},
                        "timeout_s": 4}},
        {"wait": {"name": "never reached", "duration_s": 1}},
    ]}))
    result, folder = _demo(tmp_path, "--task", str(task))
    assert result.returncode == 1, result.stdout
    # Out of reach: the step times out, or the controller reports why it cannot follow (both name the step).
    assert ("step 2 (far away) failed: timed out after 4 s" in result.stdout
            or "step 2 (far away) failed: the controller rejected a command" in result.stdout), result.stdout
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["outcome"] == "failed" and [s["passed"] for s in summary["steps"]] == [True, False]
    assert "not run" in result.stdout


def test_ctrl_c_stops_everything_and_keeps_the_records(tmp_path):
    task = tmp_path / "long.yaml"
    task.write_text(yaml.safe_dump({"name": "long", "steps": [{"wait": {"name": "a long wait", "duration_s": 300}}]}))
    runs = tmp_path / "runs"
    process = subprocess.Popen([sys.executable, "-m", "r1_wbc.ros.cli", "demo", "--runs-dir", str(runs), "--task",
                                str(task)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 120
    lines = []
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        lines.append(line)
        if "a long wait" in line or not line:
            break
    time.sleep(2.0)
    process.send_signal(signal.SIGINT)
    output = "".join(lines) + process.communicate(timeout=60)[0]
    assert process.returncode == 130, output
    (folder,) = runs.iterdir()
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["outcome"] == "interrupted"
    assert census(folder / "recording.mcap")["/hdas/feedback_torso"].messages > 0  # finished, readable file
    pids = [int(line.split("(pid ")[1].split(")")[0]) for line in output.splitlines() if "(pid " in line]
    assert len(pids) == 3, output  # sim, controller, recorder
    left = [pid for pid in pids if Path(f"/proc/{pid}").exists()]
    assert not left, f"processes left running: {left}"
