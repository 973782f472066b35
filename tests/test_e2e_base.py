"""The swerve base over real ROS 2 against the simulated R1: steps, a square, odometry, timeout, brake, turning on the
spot with corrections, and a stop that keeps the wheel angles (the remote's mode 2: tests/test_e2e_remote.py).

The truth is the simulator's own base pose (``/sim/base_pose``); the stack sees only the driver's chassis feedback.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from harness import Stack, stamp_seconds
from hdas_msg.msg import MotorControl
from nav_msgs.msg import Odometry
from std_msgs.msg import Bool

from r1_wbc.base.chassis import ChassisController
from r1_wbc.robot.config import load_config

CONFIG = load_config()


class BaseWatch:
    """True base poses, odometry and chassis commands, recorded by the observer node."""

    def __init__(self, stack: Stack) -> None:
        self.lock = threading.Lock()
        self.truth: list[tuple[float, float, float, float]] = []
        self.odom: list[tuple[float, float, float, float]] = []
        self.commands: list[tuple[float, MotorControl]] = []
        stack.node.create_subscription(PoseStamped, "/sim/base_pose", self._on_truth, 100)
        stack.node.create_subscription(Odometry, "/odom", self._on_odom, 100)
        stack.node.create_subscription(MotorControl, "/motion_control/control_chassis",
                                       lambda m: self.commands.append((time.monotonic(), m)), 1000)

    def _on_truth(self, msg: PoseStamped) -> None:
        q = msg.pose.orientation
        with self.lock:
            self.truth.append((stamp_seconds(msg), msg.pose.position.x, msg.pose.position.y,
                               2.0 * math.atan2(q.z, q.w)))

    def _on_odom(self, msg: Odometry) -> None:
        q = msg.pose.pose.orientation
        with self.lock:
            self.odom.append((stamp_seconds(msg), msg.pose.pose.position.x, msg.pose.pose.position.y,
                              2.0 * math.atan2(q.z, q.w)))

    def true_twist(self, window: float = 1.0) -> np.ndarray:
        """The base twist in its own frame over the last ``window`` seconds of true poses (m/s, rad/s), by their
        stamps (a loaded machine publishes fewer poses per second). The span starts at the latest pose at or before
        the window's start, so a gap in the poses longer than the window (a stall of this machine) gives the mean
        twist across the gap rather than a span of one pose (0/0)."""
        with self.lock:
            samples = np.array(self.truth[-int(window * 1000):])
        first = max(int(np.searchsorted(samples[:, 0], samples[-1, 0] - window, side="right")) - 1, 0)
        samples = samples[first:]
        t, x, y, yaw = samples.T
        dt = t[-1] - t[0]
        heading = np.unwrap(yaw)
        omega = (heading[-1] - heading[0]) / dt
        vx_world, vy_world = (x[-1] - x[0]) / dt, (y[-1] - y[0]) / dt
        mid = 0.5 * (heading[-1] + heading[0])
        return np.array([math.cos(mid) * vx_world + math.sin(mid) * vy_world,
                         -math.sin(mid) * vx_world + math.cos(mid) * vy_world, omega])

    def yaw_rates(self, since: float, window: float = 0.2, gap: float = 0.05) -> np.ndarray:
        """True yaw rates (rad/s) over consecutive ``window``-second spans of base poses stamped after ``since`` (s,
        ROS time); spans across a gap of more than ``gap`` s between poses (the simulator skipping ahead after a
        stall of the machine) are left out."""
        with self.lock:
            samples = np.array([p for p in self.truth if p[0] >= since])
        t, heading = samples[:, 0], np.unwrap(samples[:, 3])
        rates, start = [], 0
        for end in range(1, len(t)):
            if t[end] - t[end - 1] > gap:
                start = end
            elif t[end] - t[start] >= window:
                rates.append((heading[end] - heading[start]) / (t[end] - t[start]))
                start = end
        return np.array(rates)

    def last(self, which: str) -> np.ndarray:
        with self.lock:
            return np.array(getattr(self, which)[-1][1:])

    def sim_time(self) -> float:
        """The stamp (s, the simulator's clock) of the latest true pose."""
        with self.lock:
            return float(self.truth[-1][0])


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    with Stack(tmp_path_factory.mktemp("base")) as stack:
        watch = BaseWatch(stack)
        stack.wait_for_commands()
        stack.wait_until(lambda: watch.truth and watch.odom, 10.0, "base poses and odometry")
        yield stack, watch


def drive(stack: Stack, twist: tuple[float, float, float], seconds: float, topic: str = "/cmd_vel",
          until: threading.Event | None = None) -> None:
    """Stream ``twist`` at 20 Hz for ``seconds`` or until ``until`` is set (Twist on ``/cmd_vel``, TwistStamped on
    the vendor's topic)."""
    stamped = topic != "/cmd_vel"
    msg = TwistStamped() if stamped else Twist()
    body = msg.twist if stamped else msg
    body.linear.x, body.linear.y, body.angular.z = twist
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (until and until.is_set()):
        stack.publish(type(msg), topic, msg)
        time.sleep(0.05)


def stop(stack: Stack, watch: BaseWatch) -> None:
    drive(stack, (0.0, 0.0, 0.0), 0.2)
    stack.wait_until(lambda: np.abs(watch.true_twist(0.3)).max() < 1e-3, 10.0, "the base to stop")


@pytest.mark.parametrize("twist", [(0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (0.0, 0.0, 1.0), (0.4, -0.3, 0.5)],
                         ids=["forward", "sideways", "rotation", "combined"])
def test_steps_are_tracked_at_steady_state(base, twist):
    stack, watch = base
    stop(stack, watch)
    drive(stack, twist, 3.0, topic="/motion_target/target_speed_chassis")
    measured = watch.true_twist(1.0)
    expected = np.array(twist)
    # Within 2 % of the commanded magnitude, per component.
    assert np.all(np.abs(measured - expected) <= 0.02 * np.abs(expected).max()), (measured, expected)
    stop(stack, watch)


def test_turning_on_the_spot_with_small_corrections_keeps_its_yaw_rate(base):
    """0.4 rad/s with x and y corrections of ±0.02 m/s in every message: after the ramp, the true yaw rate never
    falls below 80 % (a rear module flipping between the ±90° edges made it pulse between 0 and 0.35 rad/s).

    The premises are a stream without a silence and enough true poses: where the controller's status counts a
    command timeout during a try (the machine stalled the stream for ``chassis.command_timeout``, and the base
    rightly ramped down: a fresh clone's run dipped to 0.31 rad/s once), or the simulator's poses had gaps over most
    of it (spans across a gap are left out), the try is made again, up to three times. The rig has the same bound
    without any scheduling (tests/test_chassis.py)."""
    stack, watch = base
    rng = np.random.default_rng(5)
    msg = Twist()
    msg.angular.z = 0.4
    for _ in range(3):
        stop(stack, watch)
        before = stack.status_after(time.monotonic()).chassis.command_timeouts
        start, after_ramp = time.monotonic(), None
        while time.monotonic() < start + 6.0:
            msg.linear.x, msg.linear.y = (float(v) for v in rng.choice([-0.02, 0.02], size=2))
            stack.publish(Twist, "/cmd_vel", msg)
            if after_ramp is None and time.monotonic() > start + 1.5:  # the ramp (0.4 rad/s at 1 rad/s²) is over
                with watch.lock:
                    after_ramp = watch.truth[-1][0]
            time.sleep(0.05)
        rates = watch.yaw_rates(after_ramp)
        silent = stack.status_after(time.monotonic()).chassis.command_timeouts != before
        if not silent and len(rates) > 10:
            break
    else:
        pytest.fail("in each of three tries the twist stream went silent for the command timeout, or the simulator's "
                    "poses had gaps over most of the 4.5 s measured: a machine too loaded for this test")
    assert rates.min() >= 0.8 * 0.4, f"yaw rate down to {rates.min():.3f} rad/s: {np.round(rates, 3).tolist()}"
    stop(stack, watch)


def test_a_stop_from_a_curved_twist_keeps_the_wheel_angles(base):
    """Stopping from (0.2, −0.15, 0.3): the ramp keeps the twist's direction, so the wheels keep their angles (per-axis
    ramps swung them by up to 0.26 rad on the way down)."""
    stack, watch = base
    stop(stack, watch)
    drive(stack, (0.2, -0.15, 0.3), 2.5)
    with watch.lock:
        before, count = np.array(watch.commands[-1][1].p_des), len(watch.commands)
    drive(stack, (0.0, 0.0, 0.0), 1.5)
    stack.wait_until(lambda: np.abs(watch.true_twist(0.3)).max() < 1e-3, 10.0, "the base to stop")
    with watch.lock:
        during = np.array([np.array(m.p_des) for _t, m in watch.commands[count:]])
    deviation = np.abs(during - before).max()
    assert deviation <= 0.02, f"the wheels turned by {deviation:.3f} rad while stopping"


def test_a_square_and_back_odometry_agrees_with_the_true_pose(base):
    stack, watch = base
    stop(stack, watch)
    start_truth, start_odom = watch.last("truth"), watch.last("odom")
    distance = 0.0
    for twist in ((0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (-0.5, 0.0, 0.0), (0.0, -0.5, 0.0)):
        drive(stack, twist, 4.0)  # 2 m at 0.5 m/s, plus the ramps
        stop(stack, watch)
        distance += 2.0
    truth = watch.last("truth") - start_truth
    odom = watch.last("odom") - start_odom
    # Both pose changes are compared in their own start frames: rotate by each start heading.
    def local(delta, heading):
        c, s = math.cos(heading), math.sin(heading)
        return np.array([c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]])
    error = np.linalg.norm(local(truth, start_truth[2]) - local(odom, start_odom[2]))
    assert error < 0.01 * distance, f"odometry off by {error * 1e3:.1f} mm over {distance:.1f} m"
    assert abs(math.remainder(truth[2] - odom[2], math.tau)) < 0.01


def test_no_twist_ramps_to_zero_and_keeps_the_wheel_angles(base):
    stack, watch = base
    stop(stack, watch)
    drive(stack, (0.3, 0.3, 0.0), 1.5)
    angles = np.array(watch.commands[-1][1].p_des)
    time.sleep(CONFIG.chassis.command_timeout + 1.5)
    assert np.abs(watch.true_twist(0.3)).max() < 1e-3
    np.testing.assert_allclose(np.array(watch.commands[-1][1].p_des), angles, atol=1e-3)
    assert stack.group("chassis").mode == "stopped"


def test_brake_turns_the_modules_to_the_locking_pattern_at_rest(base):
    stack, watch = base
    stop(stack, watch)
    lock = ChassisController(CONFIG).lock_angles
    stack.publish(Bool, "/motion_target/brake_mode", Bool(data=True))
    stack.wait_until(lambda: np.abs(np.array(watch.commands[-1][1].p_des) - lock).max() < 1e-3, 5.0, "the lock")
    stack.publish(Bool, "/motion_target/brake_mode", Bool(data=False))


def test_bad_twists_are_rejected_and_over_limit_twists_clamped(base):
    stack, watch = base
    stop(stack, watch)
    drive(stack, (float("nan"), 0.0, 0.0), 0.3)
    assert "non-finite" in stack.last_rejection()
    assert np.abs(watch.true_twist(0.3)).max() < 1e-3
    drive(stack, (50.0, 0.0, 0.0), 0.3)
    stack.wait_until(lambda: "absurd" in stack.last_rejection(), 2.0, "the rejection")
    # 2.5 m/s asked, streamed until the base drives steadily (synchronised on the true twist, not on a fixed 2.5 s:
    # a safety pause of a loaded machine once left it at 1.23 m/s then): it drives the documented 1.5, no more.
    done = threading.Event()
    streamer = threading.Thread(target=drive, args=(stack, (2.5, 0.0, 0.0), 20.0, "/cmd_vel", done))
    streamer.start()
    try:
        stack.wait_until(lambda: watch.true_twist(0.5)[0] == pytest.approx(1.5, rel=0.02), 15.0,
                         "the base at the clamped 1.5 m/s")
        assert "clamped" in " ".join(stack.controller_status.chassis.warnings)
        reached = watch.sim_time()  # then a second more on the simulator's clock: still 1.5, not more
        stack.wait_until(lambda: watch.sim_time() >= reached + 1.0, 10.0, "a second of driving")
        speed = float(np.hypot(*watch.true_twist(0.5)[:2]))
        assert speed <= 1.5 * 1.02, f"the base drove {speed:.3f} m/s, over the 1.5 m/s limit"
    finally:
        done.set()
        streamer.join()
    stop(stack, watch)


def test_a_fast_curved_twist_is_held_inside_the_tip_over_margin_and_the_status_says_so(base):
    """(1.5, 1.5, 3.0) was clamped per axis to 2.1 m/s with 3 m/s² sideways: the base now drives it scaled as a
    whole, with |v| ≤ 1.5 m/s and the centripetal acceleration |v|·|ω| within the margin the status reports."""
    stack, watch = base
    stop(stack, watch)
    drive(stack, (1.5, 1.5, 3.0), 4.0)
    measured = watch.true_twist(1.0)
    chassis = stack.controller_status.chassis
    speed = math.hypot(measured[0], measured[1])
    assert speed <= 1.5 * 1.02, measured
    assert speed * abs(measured[2]) <= 1.05 * chassis.tip_over_margin, (measured, chassis.tip_over_margin)
    assert measured[2] > 0.5 and speed > 0.3, f"the twist should still be driven, scaled: {measured}"
    assert chassis.limited_by.startswith("tip-over margin"), chassis.limited_by
    stop(stack, watch)
