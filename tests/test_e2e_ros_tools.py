"""What ROS 2 tools see, end to end (sim and controller processes, real ROS 2): /tf against Pinocchio's forward
kinematics of the fed-back joints, /robot_description for a late subscriber, /joint_states at its rate, live
parameters (a gain ramped into the motor commands, a bad value refused with the config file's message, the dump
loading back), and a demo recording that Foxglove can show with the layout in configs/."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from harness import STALL_TOLERANT, Stack, stamp_seconds
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from r1_wbc.robot.config import REPO_ROOT, ConfigError, load_config, merge
from r1_wbc.robot.model import DEFAULT_URDF, GROUP_JOINTS, MOTOR_GROUPS
from r1_wbc.robot.tuning import retuned

MODEL = pin.buildModelFromUrdf(str(DEFAULT_URDF))  # the reference: Pinocchio on the same file
DATA = MODEL.createData()
LINKS = {frame.name for frame in MODEL.frames if frame.type == pin.FrameType.BODY}
MOVING = {name for name in MODEL.names[1:]}
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LAYOUT = REPO_ROOT / "configs" / "foxglove_layout.json"
JOINT_STATES_RATE = 100.0  # Hz, configs/r1.yaml publish.joint_states_rate_hz
TF_RATE = 50.0


def _key(stamp) -> tuple[int, int]:
    return stamp.sec, stamp.nanosec


def _matrix(transform) -> np.ndarray:
    t, r = transform.translation, transform.rotation
    pose = np.eye(4)
    pose[:3, :3] = pin.Quaternion(r.w, r.x, r.y, r.z).toRotationMatrix()
    pose[:3, 3] = t.x, t.y, t.z
    return pose


def _in_base(edges: dict[str, tuple[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Every link's pose in base_link, composing the parent → child transforms of /tf and /tf_static."""
    poses = {"base_link": np.eye(4)}

    def pose(link: str) -> np.ndarray:
        if link not in poses:
            parent, local = edges[link]
            poses[link] = pose(parent) @ local
        return poses[link]

    return {link: pose(link) for link in [*edges, "base_link"]}


def _pinocchio_poses(names: list[str], positions: list[float]) -> dict[str, np.ndarray]:
    q = pin.neutral(MODEL)
    for name, value in zip(names, positions):
        joint = MODEL.joints[MODEL.getJointId(name)]
        if joint.nq == 2:  # continuous: cos, sin
            q[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            q[joint.idx_q] = value
    pin.framesForwardKinematics(MODEL, DATA, q)
    return {link: DATA.oMf[MODEL.getFrameId(link, pin.FrameType.BODY)].homogeneous for link in LINKS}


class Tools:
    """The observer's subscriptions to the robot state topics (what RViz and Foxglove subscribe to)."""

    def __init__(self, stack: Stack) -> None:
        self.stack = stack
        self.joint_states: list[tuple[float, JointState]] = []
        self.tf: list[tuple[float, TFMessage]] = []
        self.static: list[TFMessage] = []
        node = stack.node
        node.create_subscription(JointState, "/joint_states", lambda m: self._add(self.joint_states, m), DEEP)
        node.create_subscription(TFMessage, "/tf", lambda m: self._add(self.tf, m), DEEP)
        node.create_subscription(TFMessage, "/tf_static", self.static.append, LATCHED)

    def _add(self, into: list, msg) -> None:
        with self.stack.lock:
            into.append((time.monotonic(), msg))


# --- a demo recording, as Foxglove opens it (first: the demo refuses to start beside the stack below) ---------

def _resolve(msg, path: str) -> list:
    """The values a Foxglove message path (``field.sub[0]``, ``list[:]{name=="x"}.field``) selects in ``msg``."""
    values = [msg]
    for name, index, condition in re.findall(r'(\w+)(\[[^\]]*\])?(\{[^}]*\})?', path):
        values = [getattr(value, name) for value in values]
        if index == "[:]":
            values = [item for value in values for item in value]
        elif index:
            values = [value[int(index[1:-1])] for value in values]
        if condition:
            field, wanted = re.fullmatch(r'\{(\w+)=="([^"]*)"\}', condition).groups()
            values = [value for value in values if getattr(value, field) == wanted]
    return values


def _layout_paths(layout: dict) -> dict[str, list[str]]:
    """The topics a Foxglove layout shows, each with the message paths its plots read (empty: drawn in 3D)."""
    paths: dict[str, list[str]] = {}
    for name, panel in layout["configById"].items():
        if name.startswith("3D!"):
            for topic in panel["topics"]:
                paths.setdefault(topic, [])
        if name.startswith("Plot!"):
            for series in [*panel["paths"], *([panel["xAxisPath"]] if "xAxisPath" in panel else [])]:
                topic, _, field = series["value"].partition(".")
                paths.setdefault(topic, []).append(field)
    return paths


@pytest.fixture(scope="module")
def demo_recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo_recording")
    task = tmp / "tools.yaml"
    task.write_text(yaml.safe_dump({"name": "ros tools", "steps": [
        {"move_joints": {"name": "ready", "pose": "ready"}},
        {"move_hands": {"name": "hands forward", "frame": "base_link", "left": {"offset": [0.05, 0.0, 0.05]},
                        "right": {"offset": [0.05, 0.0, 0.05]}}},
        {"drive": {"name": "forward", "twist": [0.2, 0.0, 0.0], "duration_s": 1.5}},
    ]}))
    config = tmp / "r1.yaml"
    config.write_text(yaml.safe_dump(merge(yaml.safe_load((REPO_ROOT / "configs" / "r1.yaml").read_text()),
                                           STALL_TOLERANT)))
    result = subprocess.run([sys.executable, "-m", "r1_wbc.ros.cli", "demo", "--task", str(task), "--config",
                             str(config), "--runs-dir", str(tmp / "runs")], capture_output=True, text=True,
                            timeout=300, env=dict(os.environ))
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    (folder,) = (tmp / "runs").iterdir()
    return folder / "recording.mcap"


def _decoded(path: Path, topics: list[str]) -> dict[str, list]:
    found: dict[str, list] = {topic: [] for topic in topics}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(topics=topics):
            found[channel.topic].append(msg)
    return found


def test_a_demo_recording_holds_tf_static_tf_and_the_robot_description(demo_recording):
    found = _decoded(demo_recording, ["/tf", "/tf_static", "/robot_description"])
    children = {t.child_frame_id for msg in found["/tf"] for t in msg.transforms}
    static = {t.child_frame_id for msg in found["/tf_static"] for t in msg.transforms}
    assert "base_link" in children and "sim_true_base_link" in children
    assert (children | static | {"base_link"}) >= LINKS and static.isdisjoint(children)
    (description,) = found["/robot_description"]
    assert pin.buildModelFromXML(description.data).nv == MODEL.nv


def test_the_foxglove_layout_shows_what_the_recording_holds(demo_recording):
    layout = json.loads(LAYOUT.read_text())
    paths = _layout_paths(layout)
    assert {"/robot_description", "/motion_target/target_pose_arm_left", "/odom"} <= set(paths)
    found = _decoded(demo_recording, list(paths))
    for topic, fields in paths.items():
        assert found[topic], f"the layout shows {topic}, which the recording does not hold"
        for field in fields:
            values = [value for msg in found[topic] for value in _resolve(msg, field)]
            assert values and all(isinstance(v, (int, float)) for v in values), f"{topic}.{field}: {values[:3]}"


# --- the live robot state and parameters ------------------------------------------------------------------

@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("ros_tools")) as stack:
        tools = Tools(stack)
        stack.wait_for_commands()
        stack.wait_until(lambda: tools.static and len(tools.tf) > 20, 20, "/tf and /tf_static")
        yield stack, tools


def test_every_link_on_tf_is_forward_kinematics_of_the_fed_back_joints(stack):
    stack, tools = stack
    since = time.monotonic()
    stack.wait_until(lambda: time.monotonic() - since > 2.0, 5, "two seconds of /tf")
    with stack.lock:
        joint_states = {_key(msg.header.stamp): msg for _t, msg in tools.joint_states}
        tf = [msg for _t, msg in tools.tf]
        fed_back = {group: {tuple(p[:len(GROUP_JOINTS[group])]) for _s, p in stack.stamped[group]}
                    for group in MOTOR_GROUPS}
        # A /joint_states message is compared exactly where this observer has the feedback around it: after the
        # first feedback it received (its subscriptions may match the simulator's publishers after the controller's
        # do) and before the latest (its executor lags behind the stack's messages).
        heard = (max(min(s for s, _p in stack.stamped[group]) for group in MOTOR_GROUPS) + 0.05,
                 min(max(s for s, _p in stack.stamped[group]) for group in MOTOR_GROUPS) - 0.05)
    samples = {group: np.array(sorted(values)) for group, values in fed_back.items()}
    static = {t.child_frame_id: (t.header.frame_id, _matrix(t.transform)) for t in tools.static[0].transforms}
    checked = odometry = matched = compared = 0
    sim_truth = False
    for msg in tf:
        if msg.transforms[0].child_frame_id == "sim_true_base_link":  # the simulator's truth, beside our odometry
            assert msg.transforms[0].header.frame_id == "odom"
            sim_truth = True
            continue
        stamps = {_key(t.header.stamp) for t in msg.transforms}
        assert len(stamps) == 1, "one stamp per /tf message"
        state = joint_states.get(stamps.pop())
        if state is None:
            continue
        links = [t for t in msg.transforms if t.header.frame_id != "odom"]
        odometry += len(links) < len(msg.transforms)  # odom → base_link, once the chassis has reported
        names, positions = list(state.name), list(state.position)
        assert set(names) == MOVING and len(positions) == len(names)
        for group in MOTOR_GROUPS:  # /joint_states carries the driver's feedback as it came
            values = tuple(positions[names.index(joint)] for joint in GROUP_JOINTS[group])
            if heard[0] < stamp_seconds(state) < heard[1]:
                matched += values in fed_back[group]
                compared += 1
            nearest = float(np.abs(samples[group] - values).max(axis=1).min())
            assert nearest < 1e-3, f"{group}: {values} is {nearest:.2e} rad from every fed-back position"
        edges = dict(static)
        edges.update({t.child_frame_id: (t.header.frame_id, _matrix(t.transform)) for t in links})
        poses = _in_base(edges)
        assert set(poses) == LINKS
        reference = _pinocchio_poses(names, positions)
        for link in LINKS:
            error = np.abs(poses[link][:3, 3] - reference[link][:3, 3]).max()
            assert error < 1e-6, f"{link}: {error} m from forward kinematics"
            assert np.abs(poses[link][:3, :3] - reference[link][:3, :3]).max() < 1e-6, link
        checked += 1
    assert checked >= 20, f"only {checked} /tf messages had a /joint_states message of the same stamp"
    # Exactly a fed-back sample (but the few this observer dropped: best effort, on a loaded machine).
    assert compared >= 30 and matched >= 0.98 * compared, \
        f"only {matched} of {compared} joint groups were exactly a fed-back sample"
    assert odometry >= checked - 5, "odom -> base_link missing from /tf"
    assert sim_truth, "no odom -> sim_true_base_link from the simulator"


def test_a_late_subscriber_gets_the_robot_description_and_the_static_links(stack):
    stack, _tools = stack
    described: list[String] = []
    static: list[TFMessage] = []
    stack.node.create_subscription(String, "/robot_description", described.append, LATCHED)
    stack.node.create_subscription(TFMessage, "/tf_static", static.append, LATCHED)
    stack.wait_until(lambda: described and static, 10, "/robot_description and /tf_static (transient-local)")
    model = pin.buildModelFromXML(described[0].data)
    for joints in GROUP_JOINTS.values():
        for joint in joints:
            assert model.existJointName(joint), joint
    assert model.nv == MODEL.nv
    fixed = {t.child_frame_id for t in static[0].transforms}
    assert fixed == {"left_gripper_link", "right_gripper_link", "left_arm_base_link", "right_arm_base_link",
                     "zed_link", "left_realsense_link", "right_realsense_link"}


def test_joint_states_carry_every_joint_at_their_rate(stack):
    stack, tools = stack
    with stack.lock:
        start = len(tools.joint_states), len(tools.tf)
    since = time.monotonic()
    stack.wait_until(lambda: time.monotonic() - since > 4.0, 8, "four seconds of /joint_states")
    with stack.lock:
        window = tools.joint_states[start[0]:]
        tf = [stamp_seconds(msg.transforms[0]) for _t, msg in tools.tf[start[1]:]
              if msg.transforms[0].child_frame_id == "base_link"]
    # Rates by the messages' stamps (each carries the feedback it was published with), not by their arrival: after
    # a stall of this observer the messages queued meanwhile arrive together (138 Hz by arrival, fresh-clone run).
    stamps = np.array([stamp_seconds(msg) for _t, msg in window])
    rate = (len(stamps) - 1) / (stamps.max() - stamps.min())
    tf_rate = (len(tf) - 1) / (max(tf) - min(tf))
    # A shared 2-core machine runs sim, controller and test: within a factor a stall cannot break but a wrong rate
    # (or every other message lost) would.
    assert 0.6 * JOINT_STATES_RATE <= rate <= 1.3 * JOINT_STATES_RATE, rate
    assert 0.6 * TF_RATE <= tf_rate <= 1.3 * TF_RATE, tf_rate
    for _t, msg in window:
        assert set(msg.name) == MOVING and len(msg.position) == len(msg.velocity) == len(msg.effort) == len(MOVING)


def _set(stack: Stack, name: str, value) -> tuple[bool, str]:
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    result = stack.call(SetParameters, "/r1_wbc/set_parameters", request).results[0]
    return result.successful, result.reason


def _get(stack: Stack, name: str):
    response = stack.call(GetParameters, "/r1_wbc/get_parameters", GetParameters.Request(names=[name]))
    return parameter_value_to_python(response.values[0])


def _kp_since(stack: Stack, since: float) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (s, the controller's tick) and kp of the left arm's commands received since ``since`` (monotonic)."""
    with stack.lock:
        commands = [(stamp_seconds(msg), list(msg.kp)) for t, msg in stack.commands["left_arm"] if t >= since]
    return np.array([t for t, _kp in commands]), np.array([kp for _t, kp in commands])


def test_a_gain_set_over_ros_ramps_into_the_motor_commands(stack):
    stack, _tools = stack
    config = load_config(stack.config_path)
    old, new = np.array(config.left_arm.kp), np.array(config.left_arm.kp) / 2
    since = time.monotonic()
    assert _set(stack, "left_arm.kp", list(new)) == (True, "")
    stack.wait_until(lambda: np.array_equal(_kp_since(stack, since)[1][-1:].ravel(), new), 10,
                     "left_arm commands with the new kp")
    times, kp = _kp_since(stack, since)
    share = (kp - old) / (new - old)  # 0 before, 1 after: one share for every joint (a ramp, not a step)
    np.testing.assert_allclose(share, share[:, :1].repeat(6, axis=1), atol=1e-4)
    assert np.all(np.diff(share[:, 0]) >= -1e-6), "the ramp goes one way"
    between = (share[:, 0] > 1e-3) & (share[:, 0] < 1 - 1e-3)
    assert between.sum() >= 10, f"{between.sum()} commands on the way from {old} to {new}"
    # A ramp advances by the real period of each tick (never more than 0.1 s): it spans the ramp time in stamps.
    started, ended = times[np.argmax(share[:, 0] > 1e-3)], times[np.argmax(share[:, 0] >= 1.0)]
    assert ended - started >= config.safety.gain_ramp_time - 0.02, "ramped over the gain ramp time"
    assert _get(stack, "left_arm.kp") == list(new)
    with stack.lock:
        right = list(stack.commands["right_arm"][-1][1].kp)
    assert right == config.right_arm.kp


def test_a_bad_value_is_refused_with_the_config_file_s_message(stack, tmp_path):
    stack, _tools = stack
    kept = _get(stack, "left_arm.kp")
    bad = [-1.0] + kept[1:]
    file = tmp_path / "bad.yaml"
    file.write_text(yaml.safe_dump(merge(yaml.safe_load(stack.config_path.read_text()), {"left_arm": {"kp": bad}})))
    with pytest.raises(ConfigError) as from_file:
        load_config(file)
    accepted, reason = _set(stack, "left_arm.kp", bad)
    assert not accepted
    assert reason == str(from_file.value).replace(str(file), "parameters")
    assert "left_arm.kp[0]: Input should be greater than or equal to 0" in reason
    since = time.monotonic()
    stack.wait_until(lambda: time.monotonic() - since > 0.5, 5, "half a second of commands")
    _times, kp = _kp_since(stack, since)
    assert len(kp) and np.all(kp == kept), "the refused value changed the commands"
    assert _get(stack, "left_arm.kp") == kept
    accepted, reason = _set(stack, "control_rate_hz", 100.0)
    assert not accepted and "read-only" in reason


def test_the_dump_loads_back_into_the_live_configuration(stack, tmp_path):
    stack, _tools = stack
    dumped = tmp_path / "live.yaml"
    result = subprocess.run([sys.executable, "-m", "r1_wbc.ros.cli", "params", "--dump", str(dumped)],
                            capture_output=True, text=True, timeout=60, env=dict(os.environ))
    assert result.returncode == 0, result.stdout + result.stderr
    live = retuned(load_config(stack.config_path), {"left_arm.kp": _get(stack, "left_arm.kp")}, "test",
                   stack.robot)
    assert load_config(dumped) == live
