"""Soak run: the simulated R1 and the controller for a while under random valid commands, with faults injected.

Starts ``r1-wbc sim`` and ``r1-wbc run`` (the test harness's processes, the configured watchdog thresholds), then sends
random valid commands (joint targets, hand targets, base twists, gripper strokes, free-drive on and off) and checks
every motor command the controller publishes against invariants read from the config and URDF
(``tests/invariants.py``) as it arrives. With ``--fault-every N`` it injects a fault about every N seconds, in turn:
a feedback gap of 30-300 ms, a driver error code raised and cleared (then ``/r1_wbc/reset``), a second controller
started and stopped, the simulator killed and restarted, the e-stop engaged and reset, a burst of invalid commands.
Each fault's report says whether the controller reached the safe state the README specifies, and left it as
specified, with the times, read from the controller's own log of its safety-state changes.

Prints the commands sent, the invariant violations (must be 0), the output guard's corrections inside and outside
fault windows (outside must be 0), the loop's rate, late ticks, missed deadlines and tick p99 (``/r1_wbc/status``),
the safety events, and the controller's memory growth and its slope after the warm-up.

    .venv/bin/python bench/soak.py --duration 150
    .venv/bin/python bench/soak.py --duration 3600 --fault-every 60
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

# Fast DDS over loopback UDP, as the tests run it: the simulator restart would otherwise meet Fast-DDS#5053
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT")
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                      str(Path(__file__).resolve().parent.parent / "configs" / "fastdds_loopback_udp.xml"))
os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import invariants  # noqa: E402
import random_commands  # noqa: E402
import numpy as np  # noqa: E402
import psutil  # noqa: E402
from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from harness import COMMANDS, FEEDBACK, Stack  # noqa: E402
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
# /sim/set_feedback's key of each group's feedback topic ("feedback_arm_left"), and its status topic's suffix
# (/hdas/feedback_status_arm_left), from the harness's topics
FEEDBACK_KEYS = {group: topic.rsplit("/", 1)[1] for group, topic in FEEDBACK.items()}
STATUS_KEYS = {group: key.removeprefix("feedback_") for group, key in FEEDBACK_KEYS.items()}
# "[WARN] [1797601466.943881170] [r1_wbc]: safety: left_arm: ok -> hold (left_arm feedback 0.051 s old)" (a change of
# safety state has its reasons in parentheses; a change of mode, "left_arm: ik -> hold", has none)
STATE_CHANGE = re.compile(r"\[(\d+\.\d+)\] \[r1_wbc\]: (?:safety: )?(\w+): (\w+) -> (\w+) \(")
SETTLE = 5.0  # s: the most a fault's safe state may take to be reached, or left once the fault is gone


class SoakStack(Stack):
    """The harness's stack, checking each motor command on arrival instead of keeping it (hours of messages)."""

    def __init__(self, tmp_path: Path) -> None:
        configured = CONFIG.safety.model_dump(include={"feedback_timeout", "feedback_lost_timeout"})
        super().__init__(tmp_path, config_overrides={"safety": configured})
        self.limits = invariants.load_limits()  # from configs/r1.yaml and the URDF, not the guard's objects
        self.last: dict[str, tuple[float, np.ndarray]] = {}
        self.received = 0
        self.violations: list[str] = []

    def _on_command(self, group: str, msg: MotorControl, at: float) -> None:
        command = {key: np.array(list(getattr(msg, key)), float) for key in invariants.FIELDS}
        stamp = codec.stamp_to_seconds(msg.header.stamp)
        previous_stamp, previous = self.last.get(group, (stamp, None))
        if stamp < previous_stamp:  # two publishers interleaved, or a clock that went back: say which, not a "jump"
            publishers = self.node.get_publishers_info_by_topic(COMMANDS[group])
            with self.lock:
                self.received += 1
                self.violations.append(
                    f"{group} at {stamp:.3f}: stamped {(previous_stamp - stamp) * 1e3:.2f} ms before the previous "
                    f"command; publishers on the topic now: " + ", ".join(
                        f"{info.node_namespace.rstrip('/')}/{info.node_name} gid "
                        f"{bytes(info.endpoint_gid).hex()[:16]}" for info in publishers))
            return
        # |Δp_des| ≤ v_max times the time between the stamps (taken at each tick's start)
        # (2e-5 s: a stamp is read off the ROS clock microseconds after the loop's own clock)
        problems = invariants.violations(self.limits[group], command, previous,
                                         (stamp - previous_stamp) * 1.0001 + 2e-5)
        self.last[group] = (stamp, command["p_des"])
        with self.lock:
            self.received += 1
            self.violations += [f"{group} at {stamp:.3f}: {p}" for p in problems]

    def _on_feedback(self, group: str, msg: JointState, at: float) -> None:
        with self.lock:  # keep only the latest sample: hand positions need no history here
            self.feedback[group] = [(at, np.asarray(msg.position, float))]


def random_command(stack: SoakStack, rng: np.random.Generator) -> str:
    """Send one random valid command (``tests/random_commands.py``); returns what it was."""
    kind, *args = random_commands.draw(rng, CONFIG)
    if kind == "joints":
        group, target = args
        stack.publish(JointState, JOINT_TOPICS[group], JointState(position=[float(x) for x in target]))
        return f"{group} joint target"
    if kind == "hand":
        side, offset = args
        msg = PoseStamped()
        msg.header.frame_id = "base_link"
        position = stack.hand_position(f"{side}_arm") + offset
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in position)
        msg.pose.orientation.w = 0.0  # position only
        stack.publish(PoseStamped, f"/motion_target/target_pose_arm_{side}", msg)
        return f"{side}_arm hand target"
    if kind == "twist":
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = args[0]
        stack.publish(Twist, "/cmd_vel", twist)
        return "base twist"
    if kind == "stroke":
        side, stroke = args
        stack.publish(Float32, f"/r1_wbc/target_gripper_{side}", Float32(data=stroke))
        return "gripper stroke"
    side, enabled = args
    stack.call(SetBool, f"/r1_wbc/free_drive_{side}", SetBool.Request(data=enabled))
    return "free-drive switch"


@dataclass
class FaultReport:
    """One injected fault: what was expected of the controller, and what its log shows it did."""

    name: str
    at: float          # s since the soak's start
    ok: bool
    detail: str


def state_changes(stack: SoakStack, since: float) -> list[tuple[float, str, str, str]]:
    """(wall-clock s, group, old state, new state) of every safety-state change the controller logged after
    ``since`` (wall-clock s)."""
    found = []
    for line in stack.log("controller").splitlines():
        match = STATE_CHANGE.search(line)
        if match and float(match.group(1)) > since:
            found.append((float(match.group(1)), match.group(2), match.group(3), match.group(4)))
    return found


def wait_for(predicate: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def entered_and_left(stack: SoakStack, groups: list[str], safe: str, since: float, ended: float) -> tuple[bool, str]:
    """Whether each of ``groups`` entered ``safe`` after ``since`` and was back to ``ok`` after ``ended`` (wall-clock
    s), within :data:`SETTLE`; with the times it took."""
    parts, good = [], True
    for group in groups:
        def changes() -> list[tuple[float, str, str, str]]:
            return [c for c in state_changes(stack, since) if c[1] == group]

        def entered() -> float | None:
            return next((t for t, _g, _old, new in changes() if new == safe), None)

        def left() -> float | None:  # back to ok once the fault is gone and the safe state was reached
            after = max(ended, entered() or ended)
            return next((t for t, _g, _old, new in changes() if new == "ok" and t > after), None)

        wait_for(lambda: left() is not None, SETTLE)
        t_in, t_out = entered(), left()
        good &= t_in is not None and t_in - since <= SETTLE and t_out is not None
        parts.append(f"{group} {safe} after " + (f"{t_in - since:.3f} s" if t_in else "never")
                     + ", ok " + (f"{t_out - ended:.3f} s after the fault ended" if t_out else "never"))
    return good, "; ".join(parts)


def feedback_gap(stack: SoakStack, rng: np.random.Generator) -> tuple[bool, str]:
    """One group's joint feedback silent for 30-300 ms: beyond ``feedback_timeout`` that group holds, and it
    resumes on fresh feedback (beyond ``feedback_lost_timeout`` the whole stack damps)."""
    group = str(rng.choice(MOTOR_GROUPS))
    gap = float(rng.uniform(0.03, 0.3))
    since = time.time()
    stack.set_feedback(FEEDBACK_KEYS[group], enabled=False)
    time.sleep(gap)
    ended = time.time()  # the feedback may resume, and the group be released, before the service answers
    stack.set_feedback(FEEDBACK_KEYS[group], enabled=True)
    safety = CONFIG.safety
    if gap < safety.feedback_timeout:  # the watchdog must not act (a stall of this machine may still pause it)
        return True, f"{group} feedback silent {gap * 1e3:.0f} ms, under the {safety.feedback_timeout:g} s timeout"
    safe = "damped_hold" if gap > safety.feedback_lost_timeout + 0.05 else "hold"
    good, detail = entered_and_left(stack, [group], safe, since, ended)
    if not good and safe == "hold" and gap < safety.feedback_timeout + 0.03:  # too close to the threshold to demand
        return True, f"{group} feedback silent {gap * 1e3:.0f} ms (near the timeout): {detail}"
    return good, f"{group} feedback silent {gap * 1e3:.0f} ms: {detail}"


def driver_error(stack: SoakStack, rng: np.random.Generator) -> tuple[bool, str]:
    """A driver error code on one joint: that group damps and refuses targets; after the driver clears it,
    ``/r1_wbc/reset`` releases it."""
    group = str(rng.choice(MOTOR_GROUPS))
    joint = f"{group}_joint{int(rng.integers(1, len(CONFIG.group(group).kp) + 1))}"
    since = time.time()
    stack.inject_error(STATUS_KEYS[group], joint, 5)
    reached = wait_for(lambda: stack.group(group).safety_state == "damped_hold", SETTLE)
    time.sleep(1.0)
    stack.inject_error(STATUS_KEYS[group], joint, 0)
    ended = time.time()  # the reset releases within its own call: its "-> ok" comes before the answer
    released = wait_for(lambda: stack.trigger("/r1_wbc/reset").success, SETTLE)
    good, detail = entered_and_left(stack, [group], "damped_hold", since, ended)
    return good and reached and released, f"error 5 on {joint}, reset {'accepted' if released else 'refused'}: " \
        f"{detail}"


def second_controller(stack: SoakStack, rng: np.random.Generator) -> tuple[bool, str]:
    """A second ``r1-wbc run`` on the graph for a while: it yields to us (the older one), we never yield, and
    nothing changes when it leaves."""
    since = time.time()
    stack.start_process("controller2", "run", "--config", str(stack.config_path))
    with stack.lock:
        ours = set(stack.statuses)
    def states() -> dict[str, str]:  # the second controller's motor groups' safety states
        with stack.lock:
            theirs = [stack.statuses[i] for i in set(stack.statuses) - ours]
        return {g.name: g.safety_state for g in theirs[-1].groups if g.name in MOTOR_GROUPS} if theirs else {}

    heard = wait_for(lambda: bool(states()), 30.0)
    yielded = wait_for(lambda: bool(states()) and all(state == "yielded" for state in states().values()), 30.0)
    time.sleep(float(rng.uniform(1.0, 3.0)))
    yielded &= all(state == "yielded" for state in states().values())
    stack.stop_process("controller2")
    time.sleep(1.0)
    ours_yielded = [c for c in state_changes(stack, since) if c[3] == "yielded"]
    good = heard and yielded and not ours_yielded
    return good, (f"second controller heard: {heard}, it yielded every motor group: {yielded} ({states()}); "
                  f"we yielded {len(ours_yielded)} times")


def simulator_restart(stack: SoakStack, rng: np.random.Generator) -> tuple[bool, str]:
    """The simulated R1 killed and started again (a driver restart): every group damps while nothing reports,
    then holds the measured pose again."""
    since = time.time()
    stack.kill_process("sim")
    time.sleep(float(rng.uniform(1.0, 3.0)))
    stack.start_sim()
    back = wait_for(lambda: all(stack.group(g).safety_state == "ok" for g in MOTOR_GROUPS), 60.0)
    ended = time.time()
    good, detail = entered_and_left(stack, list(MOTOR_GROUPS), "damped_hold", since, since)
    return good and back, f"down {ended - since:.1f} s until ok: {detail}"


def estop_and_reset(stack: SoakStack, rng: np.random.Generator) -> tuple[bool, str]:
    """The e-stop: arms and torso in damped hold, targets refused, until ``/r1_wbc/reset``."""
    since = time.time()
    engaged = stack.trigger("/r1_wbc/estop").success
    time.sleep(float(rng.uniform(0.5, 2.0)))
    still = bool(stack.estop())
    ended = time.time()
    released = stack.trigger("/r1_wbc/reset").success
    good, detail = entered_and_left(stack, list(MOTOR_GROUPS), "damped_hold", since, ended)
    return good and engaged and still and released, f"engaged {engaged}, latched {still}, reset {released}: " \
        f"{detail}"


def invalid_burst(stack: SoakStack, rng: np.random.Generator) -> tuple[bool, str]:
    """A burst of invalid commands (NaN, out of range, wrong length, unknown frame): each is rejected, and no
    group changes its safety state."""
    with stack.lock:
        before = stack.controller_status.rejected_count if stack.controller_status else 0
    since = time.time()
    bad = []
    for _ in range(10):
        group = str(rng.choice(MOTOR_GROUPS))
        ready = np.array(CONFIG.ready_pose[group], float)
        bad.append((JointState, JOINT_TOPICS[group], JointState(position=[float("nan")] + list(ready[1:]))))
        bad.append((JointState, JOINT_TOPICS[group], JointState(position=list(ready + 10.0))))
        bad.append((JointState, JOINT_TOPICS[group], JointState(position=list(ready[:-1]))))
        pose = PoseStamped()
        pose.header.frame_id = "map"
        pose.pose.orientation.w = 1.0
        bad.append((PoseStamped, "/motion_target/target_pose_arm_left", pose))
    for msg_type, topic, msg in bad:
        stack.publish(msg_type, topic, msg)
        time.sleep(0.01)
    wait_for(lambda: stack.controller_status.rejected_count - before >= len(bad), SETTLE)
    rejected = stack.controller_status.rejected_count - before
    # a stall of this machine may pause a group (hold) meanwhile; nothing else may change
    changed = [c for c in state_changes(stack, since) if c[1] in MOTOR_GROUPS and c[3] not in ("hold", "ok")]
    # best-effort subscriptions may lose a message of a burst: most must arrive, and every one that does is refused
    good = rejected >= 0.9 * len(bad) and not changed
    return good, f"{rejected} of {len(bad)} rejected, {len(changed)} safety-state changes beyond a pause"


FAULTS = (feedback_gap, driver_error, second_controller, simulator_restart, estop_and_reset, invalid_burst)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=600.0, help="seconds of random commands (default 600)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--interval", type=float, default=0.5, help="mean seconds between commands (default 0.5)")
    parser.add_argument("--warmup", type=float, default=300.0,
                        help="seconds before the memory slope is measured (default 300; at most a third of the run)")
    parser.add_argument("--no-commands", action="store_true",
                        help="send nothing: the controller holds (tells its own memory use from the commands')")
    parser.add_argument("--fault-every", type=float, default=0.0,
                        help="mean seconds between injected faults, taken in turn (default 0: none)")
    parser.add_argument("--keep", type=Path, default=None,
                        help="folder to keep the processes' logs and configs in, made if missing (default: a temporary "
                             "one)")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    sent: dict[str, int] = {}
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, SoakStack(args.keep or Path(tmp)) as stack:
        stack.wait_until(lambda: stack.received > 0 and all(stack.feedback.values()), 120.0,
                         "the controller's first commands and the driver's feedback")
        controller = psutil.Process(stack.processes["controller"].pid)
        time.sleep(5.0)  # past start-up allocations
        rss_start = controller.memory_info().rss
        start = time.monotonic()
        memory: list[tuple[float, float]] = []  # (s since start, RSS MiB), every MEMORY_PERIOD
        reports: list[FaultReport] = []
        corrected_in_faults = 0
        next_fault = float(rng.exponential(args.fault_every)) if args.fault_every else float("inf")
        while time.monotonic() - start < args.duration:
            if not memory or time.monotonic() - start - memory[-1][0] >= MEMORY_PERIOD:
                memory.append((time.monotonic() - start, controller.memory_info().rss / 2**20))
            if time.monotonic() - start >= next_fault:
                fault = FAULTS[len(reports) % len(FAULTS)]
                at, before = time.monotonic() - start, stack.controller_status.guard_corrected
                try:
                    good, detail = fault(stack, rng)
                except AssertionError as exc:  # the harness could not inject it (a service that did not answer)
                    good, detail = False, f"not injected: {str(exc).splitlines()[0]}"
                time.sleep(2.0)  # the release settles before the guard's count is read
                corrected_in_faults += stack.controller_status.guard_corrected - before
                reports.append(FaultReport(fault.__name__, at, good, detail))
                next_fault = time.monotonic() - start + float(rng.exponential(args.fault_every))
                continue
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
    corrections: dict[str, int] = {}  # "joint: what" → count, from the guard's logged corrections
    for line in log.splitlines():
        if "corrected an outgoing command: " in line:
            joint, what = line.split("corrected an outgoing command: ", 1)[1].split(": ", 2)[:2]
            kind = f"{joint}: {what.split(' outside')[0].split(' ')[0]}"
            corrections[kind] = corrections.get(kind, 0) + 1
    print(f"soak: {elapsed:.0f} s of random valid commands (seed {args.seed})")
    print(f"commands sent: {sum(sent.values())} ({', '.join(f'{k} {v}' for k, v in sorted(sent.items()))})")
    print(f"motor commands checked: {received}; invariant violations: {len(violations)}")
    for line in violations[:10]:
        print(f"  {line}")
    if status is not None:
        loop = status.loop
        print(f"loop: rate {loop.rate_hz:.1f} Hz, {loop.late_ticks} late ticks and {loop.missed_deadlines} missed "
              f"deadlines of {loop.ticks} ticks, tick p99 {loop.tick_p99 * 1e3:.2f} ms (last window)")
        print(f"output guard: {status.guard_corrected} of {status.guard_checked} commands corrected, "
              f"{status.guard_corrected - corrected_in_faults} of them outside fault windows")
    if corrections:
        print("  logged corrections (joint: field, count): " + ", ".join(
            f"{k} {v}" for k, v in sorted(corrections.items(), key=lambda item: -item[1])[:8]))
    for report in reports:
        print(f"fault at {report.at:7.1f} s  {report.name:<18} {'survived' if report.ok else 'NOT AS SPECIFIED'}: "
              f"{report.detail}")
    if reports:
        print(f"faults injected: {len(reports)}, survived as specified: {sum(r.ok for r in reports)}")
    print(f"controller memory: {rss_start / 2**20:.1f} -> {rss_end / 2**20:.1f} MiB "
          f"({(rss_end - rss_start) / 2**20:+.1f} MiB, {(rss_end - rss_start) / 2**20 / (elapsed / 60):+.2f} MiB/min)")
    warmup = min(args.warmup, elapsed / 3.0)
    times, rss = (np.array(column) for column in zip(*[(t, m) for t, m in memory if t >= warmup]))
    slope = np.polyfit(times / 60.0, rss, 1)[0] if len(times) > 2 else float("nan")
    print(f"controller memory after {warmup:.0f} s of warm-up: {rss[0]:.1f} -> {rss[-1]:.1f} MiB, slope "
          f"{slope:+.3f} MiB/min (least squares over {len(times)} samples, one per {MEMORY_PERIOD:g} s)")
    print(f"safety events logged by the controller: {len(events)}"
          + (f" (e.g. {events[0].split('safety: ', 1)[1]})" if events else ""))
    return 1 if violations or not all(r.ok for r in reports) else 0


if __name__ == "__main__":
    sys.exit(main())
