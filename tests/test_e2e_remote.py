"""The robot's own remote and battery over real ROS 2 against the simulated R1: stick driving in mode 2, the silent
remote, host twists in mode 2 and back in mode 5, and a critical battery during a hand move and a base drive.

The truth is the simulator's base pose (``/sim/base_pose``) and the commands as the driver receives them; the sticks
and the battery are set through the simulator's test API (``/sim/set_sticks``, ``/sim/set_battery``), so the
controller hears them on ``/controller`` and ``/hdas/bms`` as it would from the driver.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from harness import FEEDBACK_QOS, Stack, stamp_seconds
from hdas_msg.msg import ControllerSignalStamped
from r1_wbc_msgs.srv import SetBattery, SetSticks
from std_srvs.srv import SetBool
from test_e2e_base import BaseWatch, drive, stop

from r1_wbc.robot.config import load_config

CONFIG = load_config()
REMOTE = CONFIG.remote
TIMEOUT = CONFIG.chassis.command_timeout
ALLOWANCE = 1.05  # on a_max·period, for the float32 of the wire


@pytest.fixture(scope="module")
def remote(tmp_path_factory):
    # The battery reported at 10 Hz (the driver's rate is undocumented; the simulator's default is 1 Hz), so that a
    # change reaches the controller while a motion is still under way.
    with Stack(tmp_path_factory.mktemp("remote"), sim_overrides={"publish": {"bms_rate_hz": 10.0}}) as stack:
        watch = BaseWatch(stack)
        stack.wait_for_commands()
        stack.wait_until(lambda: watch.truth and watch.odom, 10.0, "base poses and odometry")
        yield stack, watch


def sticks(stack: Stack, left_x: float = 0.0, left_y: float = 0.0, right_x: float = 0.0,
           right_y: float = 0.0) -> None:
    request = SetSticks.Request(left_x_axis=left_x, left_y_axis=left_y, right_x_axis=right_x, right_y_axis=right_y)
    assert stack.call(SetSticks, "/sim/set_sticks", request).success


def remote_mode(stack: Stack, active: bool) -> None:
    assert stack.call(SetBool, "/sim/remote_control", SetBool.Request(data=active)).success
    expected = "remote sticks" if active else "host"
    stack.wait_until(lambda: stack.controller_status.chassis.driven_by == expected, 5.0, f"driven by {expected}")


def battery(stack: Stack, charge: float) -> None:
    assert stack.call(SetBattery, "/sim/set_battery", SetBattery.Request(charge=charge)).success


def stream_twists(stack: Stack, twist: tuple[float, float, float], seconds: float,
                  until: threading.Event | None = None) -> threading.Thread:
    thread = threading.Thread(target=drive, args=(stack, twist, seconds, "/cmd_vel", until), daemon=True)
    thread.start()
    return thread


def host_drives(stack: Stack, watch: BaseWatch, vx: float) -> None:
    """Stream (vx, 0, 0) on /cmd_vel until the true speed has been within 3 % of ``vx`` for a second (7 s at most):
    synchronised on the speed, not on a fixed drive time (a stall of this machine pauses the base on stale feedback
    and it ramps up again: a CI run measured 0.14 m/s over the last second of 2.5 s)."""
    reached = threading.Event()
    host = stream_twists(stack, (vx, 0.0, 0.0), 8.0, reached)
    try:
        stack.wait_until(lambda: watch.true_twist(1.0)[0] == pytest.approx(vx, rel=0.03), 7.0,
                         f"the base at the host's {vx} m/s for a second")
    finally:
        reached.set()
        host.join()


def stick_speed(stack: Stack, watch: BaseWatch, axis: int, full_scale: float, what: str) -> np.ndarray:
    """Wait (7 s at most) until the true twist's ``axis`` has been within 3 % of ``full_scale`` for a second and return
    that second's true twist: synchronised on the speed, not on a fixed drive time. On a timeout the assertion says
    what the controller asked and measured, and how old the latest true pose was (which side stood still)."""
    try:
        stack.wait_until(lambda: watch.true_twist(1.0)[axis] == pytest.approx(full_scale, rel=0.03), 7.0,
                         f"{what} for a second")
    except AssertionError as exc:
        chassis = stack.controller_status.chassis
        with watch.lock:
            latest = watch.truth[-1][0]
        raise AssertionError(
            f"true twist {watch.true_twist(1.0)}; the controller: mode {chassis.mode}, driven by {chassis.driven_by}, "
            f"target {chassis.target.linear.x:.3f}/{chassis.target.angular.z:.3f}, commanded "
            f"{chassis.commanded.linear.x:.3f}/{chassis.commanded.angular.z:.3f}, measured "
            f"{chassis.measured.linear.x:.3f}/{chassis.measured.angular.z:.3f} (m/s, rad/s); latest true pose stamped "
            f"{time.time() - latest:.3f} s ago\n{exc}") from None
    return watch.true_twist(1.0)


def test_the_sticks_drive_the_base_in_mode_2_and_host_twists_do_not(remote):
    stack, watch = remote
    stop(stack, watch)
    remote_mode(stack, True)
    assert stack.controller_status.chassis.remote_mode == 2
    # Full forward on the translation stick, while a host streams a sideways twist that must be ignored.
    sticks(stack, left_y=1.0)
    streaming = threading.Event()
    host = stream_twists(stack, (0.0, 0.5, 0.0), 8.0, streaming)
    try:
        measured = stick_speed(stack, watch, 0, REMOTE.vx.full_scale, "the translation stick's full forward speed")
    finally:
        streaming.set()
        host.join()
    assert abs(measured[1]) < 0.01 and abs(measured[2]) < 0.01, f"host twist or yaw leaked in: {measured}"
    assert "host twist ignored" in stack.last_rejection()
    # The yaw stick alone: right stick to the left (negative x, sign −1) turns counter-clockwise at full scale.
    sticks(stack, right_x=-1.0)
    measured = stick_speed(stack, watch, 2, REMOTE.omega.full_scale, "the yaw stick's full counter-clockwise rate")
    assert np.hypot(measured[0], measured[1]) < 0.01, measured
    sticks(stack)
    stack.wait_until(lambda: np.abs(watch.true_twist(0.3)).max() < 1e-3, 5.0, "the base to stop at centred sticks")


def test_a_silent_remote_stops_the_base_within_the_twist_timeout(remote):
    stack, watch = remote
    remote_mode(stack, True)
    sticks(stack, left_y=1.0)
    stack.wait_until(lambda: watch.true_twist(0.5)[0] > 0.9 * REMOTE.vx.full_scale, 5.0, "the base driving")
    signals: list[float] = []  # stamps of the driver's /controller messages (the simulator's clock, as the poses)
    stack.node.create_subscription(ControllerSignalStamped, "/controller",
                                   lambda m: signals.append(stamp_seconds(m)), FEEDBACK_QOS)
    stack.wait_until(lambda: bool(signals), 5.0, "the remote's messages")
    stack.set_feedback("controller", enabled=False)
    # Timed from the remote's last message, not from the service call (under load the simulator answered late and
    # the silence began after it: 1.03 s measured against 1.0 once).
    heard, deadline = -1, time.monotonic() + 5.0
    while heard != len(signals):  # until 0.3 s pass without a message: the simulator has stopped publishing
        assert time.monotonic() < deadline, "the remote did not fall silent"
        heard = len(signals)
        time.sleep(0.3)
    silent_at = signals[-1]
    try:
        stack.wait_until(lambda: np.abs(watch.true_twist(0.2)).max() < 5e-3, 5.0, "the base to stop")
        # The ramp starts at the timeout and stops 0.4 m/s at 2.5 m/s² (0.16 s, plus its jerk phases): at rest no
        # sooner than the timeout (the silence, not something else, stopped it) and within 3 s. The exact bound
        # (at rest within the timeout + 0.5 s) is the rig's (tests/test_remote.py): here the simulator's and the
        # loaded machine's delays broke it (1.03 and 1.01 s against 1.0).
        after = _rest_time(watch, silent_at) - silent_at
        assert TIMEOUT <= after <= 3.0, f"at rest {after:.2f} s after the remote fell silent (timeout {TIMEOUT} s)"
    finally:
        stack.set_feedback("controller", enabled=True)
    stack.wait_until(lambda: watch.true_twist(0.5)[0] > 0.9 * REMOTE.vx.full_scale, 5.0,
                     "the sticks driving again once /controller is back")
    sticks(stack)
    stack.wait_until(lambda: np.abs(watch.true_twist(0.3)).max() < 1e-3, 5.0, "the base to stop")


def _rest_time(watch: BaseWatch, since: float) -> float:
    """The stamp (s) of the first true pose after ``since`` from which the base moved less than 0.5 mm in 0.1 s."""
    with watch.lock:
        samples = np.array([p for p in watch.truth if p[0] >= since])
    t, x, y = samples[:, 0], samples[:, 1], samples[:, 2]
    for i in range(len(t)):
        later = np.searchsorted(t, t[i] + 0.1)
        if later < len(t) and np.hypot(x[later] - x[i], y[later] - y[i]) < 5e-4:
            return float(t[i])
    raise AssertionError("the base did not come to rest")


def test_back_in_mode_5_host_twists_drive_again(remote):
    stack, watch = remote
    remote_mode(stack, True)
    remote_mode(stack, False)
    assert stack.controller_status.chassis.remote_mode == 5
    host_drives(stack, watch, 0.3)
    stop(stack, watch)


def _steps(commands: list, stamps: np.ndarray, limit: np.ndarray) -> float:
    """The largest ``|Δv_des| / (a_max·Δt)`` over consecutive commands (Δt from their stamps: the ticks' periods)."""
    velocity = np.array([list(msg.v_des) for msg in commands])
    periods = np.maximum(np.diff(stamps), 1e-4)[:, None]
    return float((np.abs(np.diff(velocity, axis=0)) / (limit * periods)).max())


def test_a_critical_battery_stops_a_hand_move_and_a_base_drive_smoothly(remote):
    stack, watch = remote
    stop(stack, watch)
    battery(stack, 80.0)
    stack.wait_until(lambda: stack.controller_status.battery.level == "ok", 5.0, "the battery ok")
    base = stream_twists(stack, (0.5, 0.0, 0.0), 8.0)
    stack.wait_until(lambda: watch.true_twist(0.3)[0] > 0.45, 5.0, "the base driving")
    target = _position_target(stack.hand_position("left_arm") + [0.25, 0.0, 0.0])
    stack.publish(PoseStamped, "/motion_target/target_pose_arm_left", target)
    stack.wait_until(lambda: np.abs(stack.command_arrays("left_arm", "v_des")[-1]).max() > 0.2, 5.0,
                     "the hand move under way")
    with stack.lock:
        arm_mark, chassis_mark = len(stack.commands["left_arm"]), len(watch.commands)
    battery(stack, 8.0)
    stack.wait_until(lambda: stack.group("left_arm").safety_state == "stopped", 5.0, "the battery stop")
    status = stack.controller_status
    assert status.battery.critical and "battery critical" in status.battery.reason
    stack.wait_until(lambda: np.abs(watch.true_twist(0.3)).max() < 1e-3, 5.0, "the base to stop")
    stack.wait_until(lambda: not np.any(stack.command_arrays("left_arm", "v_des")[-1]), 5.0, "the arm to stop")
    with stack.lock:
        arm = [msg for _t, msg in stack.commands["left_arm"][arm_mark:]]
    chassis = [msg for _t, msg in list(watch.commands)[chassis_mark:]]
    arm_limit = np.array(CONFIG.left_arm.acceleration)
    arm_steps = _steps(arm, np.array([stamp_seconds(m) for m in arm]), arm_limit)
    assert arm_steps <= ALLOWANCE, f"left arm v_des stepped {arm_steps:.2f} × a_max·period"
    wheel_steps = _steps(chassis, np.array([stamp_seconds(m) for m in chassis]),
                         np.full(3, CONFIG.chassis.acceleration_x))
    assert wheel_steps <= ALLOWANCE, f"wheel speeds stepped {wheel_steps:.2f} × a_max·period"
    base.join()
    # New targets are refused with the reason, also just above the critical level (the latch holds)...
    battery(stack, 15.0)
    stack.wait_until(lambda: stack.controller_status.battery.charge > 14.0, 5.0, "the 15 % report")
    stack.publish(PoseStamped, "/motion_target/target_pose_arm_left", target)
    stack.wait_until(lambda: "battery critical" in stack.last_rejection(), 5.0, "the pose target refused")
    drive(stack, (0.3, 0.0, 0.0), 1.0)
    assert "battery critical" in stack.last_rejection()
    assert np.abs(watch.true_twist(0.5)).max() < 1e-3
    # ...and accepted above the warning level again.
    battery(stack, 30.0)
    stack.wait_until(lambda: stack.group("left_arm").safety_state == "ok", 5.0, "the battery stop released")
    host_drives(stack, watch, 0.3)
    stop(stack, watch)
    stack.publish(PoseStamped, "/motion_target/target_pose_arm_left", target)
    stack.wait_until(lambda: stack.group("left_arm").has_target, 5.0, "the pose target accepted")


def _position_target(position: np.ndarray) -> PoseStamped:
    """A position-only hand target (the all-zero quaternion) in base_link, unstamped (a zero stamp counts as now)."""
    message = PoseStamped()
    message.header.frame_id = "base_link"
    message.pose.position.x, message.pose.position.y, message.pose.position.z = (float(v) for v in position)
    message.pose.orientation.w = 0.0
    return message
