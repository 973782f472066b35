"""Soak run: the simulated R1 and the controller for a while under random valid commands.

Starts ``r1-wbc sim`` and ``r1-wbc run`` (the test harness's processes, configured watchdog thresholds), then sends
random valid commands (joint targets, hand targets, base twists, gripper strokes, free-drive on and off) and checks
every motor command the controller publishes against the supervisor's invariants as it arrives. Prints the commands
sent, the invariant violations (must be 0), the loop's missed deadlines, rate and tick p99 (from ``r1_wbc/loop``),
the safety events the controller logged, and the controller process's memory growth.

    .venv/bin/python bench/soak.py --duration 150
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import invariants  # noqa: E402
import numpy as np  # noqa: E402
import psutil  # noqa: E402
from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from harness import Stack  # noqa: E402
from hdas_msg.msg import MotorControl  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float32  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402

from r1_wbc.robot.config import load_config  # noqa: E402
from r1_wbc.robot.model import MOTOR_GROUPS  # noqa: E402
from r1_wbc.ros import codec  # noqa: E402

CONFIG = load_config()
MEMORY_PERIOD = 10.0  # s between samples of the controller's resident memory
JOINT_TOPICS = {"torso": "/motion_target/target_joint_state_torso",
                "left_arm": "/motion_target/target_joint_state_arm_left",
                "right_arm": "/motion_target/target_joint_state_arm_right"}


class SoakStack(Stack):
    """The harness's stack, checking each motor command on arrival instead of keeping it (hours of messages)."""

    def __init__(self, tmp_path: Path) -> None:
        configured = CONFIG.safety.model_dump(include={"feedback_timeout", "feedback_lost_timeout"})
        super().__init__(tmp_path, config_overrides={"safety": configured})
        self.limits = invariants.load_limits()  # from configs/r1.yaml and the URDF, not the guard's objects
        self.last: dict[str, tuple[float, np.ndarray]] = {}
        self.received = 0
        self.violations: list[str] = []

    def _on_command(self, group: str, msg: MotorControl) -> None:
        command = {key: np.array(list(getattr(msg, key)), float) for key in invariants.FIELDS}
        stamp = codec.stamp_to_seconds(msg.header.stamp)
        previous_stamp, previous = self.last.get(group, (stamp, None))
        # |Δp_des| ≤ v_max times the time between the stamps (taken at each tick's start)
        # (2e-5 s: a stamp is read off the ROS clock microseconds after the loop's own clock)
        problems = invariants.violations(self.limits[group], command, previous,
                                         (stamp - previous_stamp) * 1.0001 + 2e-5)
        self.last[group] = (stamp, command["p_des"])
        with self.lock:
            self.received += 1
            self.violations += [f"{group} at {stamp:.3f}: {p}" for p in problems]

    def _on_feedback(self, group: str, msg: JointState) -> None:
        with self.lock:  # keep only the latest sample: hand positions need no history here
            self.feedback[group] = [(time.monotonic(), np.asarray(msg.position, float))]


def random_command(stack: SoakStack, rng: np.random.Generator) -> str:
    """Send one random valid command; returns what it was."""
    kind = rng.choice(["joints", "joints", "hand", "twist", "stroke", "free_drive"])
    if kind == "joints":
        group = str(rng.choice(MOTOR_GROUPS))
        limits = CONFIG.group(group)
        spread = 0.1 if group == "torso" else 0.4
        target = np.clip(np.array(CONFIG.ready_pose[group]) + rng.uniform(-spread, spread, len(limits.kp)),
                         limits.position_lower, limits.position_upper)
        stack.publish(JointState, JOINT_TOPICS[group], JointState(position=[float(x) for x in target]))
        return f"{group} joint target"
    if kind == "hand":
        arm = str(rng.choice(["left_arm", "right_arm"]))
        msg = PoseStamped()
        msg.header.frame_id = "base_link"
        position = stack.hand_position(arm) + rng.uniform(-0.08, 0.08, 3)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in position)
        msg.pose.orientation.w = 0.0  # position only
        stack.publish(PoseStamped, f"/motion_target/target_pose_arm_{arm.split('_')[0]}", msg)
        return f"{arm} hand target"
    if kind == "twist":
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = (float(x) for x in rng.uniform(-0.4, 0.4, 3))
        stack.publish(Twist, "/cmd_vel", twist)
        return "base twist"
    if kind == "stroke":
        side = str(rng.choice(["left", "right"]))
        stack.publish(Float32, f"/r1_wbc/target_gripper_{side}", Float32(data=float(rng.uniform(0.0, 100.0))))
        return "gripper stroke"
    side = str(rng.choice(["left", "right"]))
    stack.call(SetBool, f"/r1_wbc/free_drive_{side}", SetBool.Request(data=bool(rng.random() < 0.3)))
    return "free-drive switch"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=600.0, help="seconds of random commands (default 600)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--interval", type=float, default=0.5, help="mean seconds between commands (default 0.5)")
    parser.add_argument("--warmup", type=float, default=300.0,
                        help="seconds before the memory slope is measured (default 300; at most a third of the run)")
    parser.add_argument("--no-commands", action="store_true",
                        help="send nothing: the controller holds (tells its own memory use from the commands')")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    sent: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp, SoakStack(Path(tmp)) as stack:
        stack.wait_until(lambda: stack.received > 0 and all(stack.feedback.values()), 120.0,
                         "the controller's first commands and the driver's feedback")
        controller = psutil.Process(stack.processes["controller"].pid)
        time.sleep(5.0)  # past start-up allocations
        rss_start = controller.memory_info().rss
        start = time.monotonic()
        memory: list[tuple[float, float]] = []  # (s since start, RSS MiB), every MEMORY_PERIOD
        while time.monotonic() - start < args.duration:
            if not memory or time.monotonic() - start - memory[-1][0] >= MEMORY_PERIOD:
                memory.append((time.monotonic() - start, controller.memory_info().rss / 2**20))
            if args.no_commands:
                time.sleep(1.0)
                continue
            what = random_command(stack, rng)
            sent[what] = sent.get(what, 0) + 1
            time.sleep(float(rng.exponential(args.interval)))
        elapsed = time.monotonic() - start
        rss_end = controller.memory_info().rss
        memory.append((elapsed, rss_end / 2**20))
        time.sleep(0.5)
        status = stack.controller_status
        log = stack.log("controller")
        with stack.lock:
            received, violations = stack.received, list(stack.violations)
    events = [line for line in log.splitlines() if "safety:" in line]
    print(f"soak: {elapsed:.0f} s of random valid commands (seed {args.seed})")
    print(f"commands sent: {sum(sent.values())} ({', '.join(f'{k} {v}' for k, v in sorted(sent.items()))})")
    print(f"motor commands checked: {received}; invariant violations: {len(violations)}")
    for line in violations[:10]:
        print(f"  {line}")
    if status is not None:
        loop = status.loop
        print(f"loop: rate {loop.rate_hz:.1f} Hz, {loop.late_ticks} late ticks and {loop.missed_deadlines} missed "
              f"deadlines of {loop.ticks} ticks, tick p99 {loop.tick_p99 * 1e3:.2f} ms (last window)")
        print(f"output guard: {status.guard_corrected} of {status.guard_checked} commands corrected")
    print(f"controller memory: {rss_start / 2**20:.1f} -> {rss_end / 2**20:.1f} MiB "
          f"({(rss_end - rss_start) / 2**20:+.1f} MiB, {(rss_end - rss_start) / 2**20 / (elapsed / 60):+.2f} MiB/min)")
    warmup = min(args.warmup, elapsed / 3.0)
    times, rss = (np.array(column) for column in zip(*[(t, m) for t, m in memory if t >= warmup]))
    slope = np.polyfit(times / 60.0, rss, 1)[0] if len(times) > 2 else float("nan")
    print(f"controller memory after {warmup:.0f} s of warm-up: {rss[0]:.1f} -> {rss[-1]:.1f} MiB, slope "
          f"{slope:+.3f} MiB/min (least squares over {len(times)} samples, one per {MEMORY_PERIOD:g} s)")
    print(f"safety events logged by the controller: {len(events)}"
          + (f" (e.g. {events[0].split('safety: ', 1)[1]})" if events else ""))
    return 1 if violations else 0


if __name__ == "__main__":
    sys.exit(main())
