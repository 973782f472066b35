"""The remote's sticks and the battery, in the core and the deterministic in-process rig: the stick curve against
its documented equation, bad reports refused, stick driving and host twists in mode 2, the silent remote, the
yielding configuration, and the battery's levels, latch, warnings and stop."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from rig import CONFIG, ROBOT, Rig, ready

from r1_wbc.base.remote import stick_curve, stick_twist
from r1_wbc.control.commands import BaseTwist, CommandError, RemoteSignal, joint_target, pose_request
from r1_wbc.control.events import Level
from r1_wbc.control.state import BatteryReading
from r1_wbc.robot.config import BatteryConfig, ConfigError, load_config
from r1_wbc.safety.battery import BatteryLevel, BatteryMonitor

REMOTE = CONFIG.remote
DT = 1.0 / CONFIG.control_rate_hz


def axes(left_x: float = 0.0, left_y: float = 0.0, right_x: float = 0.0, right_y: float = 0.0) -> dict[str, float]:
    return {"left_x_axis": left_x, "left_y_axis": left_y, "right_x_axis": right_x, "right_y_axis": right_y}


# --- the stick curve ---------------------------------------------------------------------------------------


def test_the_stick_curve_follows_its_equation():
    d, e = 0.08, 0.3
    assert stick_curve(0.05, d, e) == 0.0 and stick_curve(-0.08, d, e) == 0.0  # inside the dead zone
    assert stick_curve(1.0, d, e) == pytest.approx(1.0) and stick_curve(-1.0, d, e) == pytest.approx(-1.0)
    # x = 0.5: u = 0.42 / 0.92 = 0.456522, y = 0.7·u + 0.3·u³ = 0.319565 + 0.028543 = 0.348108 (by hand)
    assert stick_curve(0.5, d, e) == pytest.approx(0.348108, abs=1e-6)
    assert stick_curve(-0.5, d, e) == pytest.approx(-0.348108, abs=1e-6)
    xs = np.linspace(0.0, 1.0, 101)
    assert np.all(np.diff([stick_curve(x, d, e) for x in xs]) >= 0.0), "the curve must be monotonic"


def test_full_deflection_gives_the_configured_full_scale_with_its_sign():
    assert stick_twist(axes(left_y=1.0), REMOTE) == pytest.approx([REMOTE.vx.full_scale, 0.0, 0.0])
    assert stick_twist(axes(left_x=1.0), REMOTE) == pytest.approx([0.0, -REMOTE.vy.full_scale, 0.0])
    assert stick_twist(axes(right_x=-1.0), REMOTE) == pytest.approx([0.0, 0.0, REMOTE.omega.full_scale])
    assert not np.any(stick_twist(axes(right_y=1.0), REMOTE)), "right_y drives nothing by default"
    # Beyond full deflection (within the input limit) is full deflection.
    assert stick_twist(axes(left_y=1.3), REMOTE)[0] == pytest.approx(REMOTE.vx.full_scale)
    flipped = REMOTE.model_copy(update={"vx": REMOTE.vx.model_copy(update={"sign": -1})})
    assert stick_twist(axes(left_y=1.0), flipped)[0] == pytest.approx(-REMOTE.vx.full_scale)
    scaled = REMOTE.model_copy(update={"input_full_scale": 660.0})
    assert stick_twist(axes(left_y=660.0), scaled)[0] == pytest.approx(REMOTE.vx.full_scale)


@pytest.mark.parametrize("report, words", [
    (axes(left_y=float("nan")), "left_y_axis = nan"),
    (axes(left_x=2.0), "outside ±1.5"),
    ({"left_x_axis": 0.0, "left_y_axis": 0.0}, "has no right_x_axis"),
])
def test_a_bad_stick_report_is_refused_with_the_reason(report, words):
    with pytest.raises(CommandError, match=re.escape(words)):
        stick_twist(report, REMOTE)


def test_the_remote_and_battery_config_are_validated_with_file_key_and_range(tmp_path):
    with pytest.raises(ConfigError, match=r"remote.*three different sticks axes"):
        load_config(overrides={"remote": {"vy": {"axis": "left_y_axis", "full_scale": 0.3}}})
    with pytest.raises(ConfigError, match=r"r1.yaml: remote.vx.full_scale: .*less than or equal to 3"):
        load_config(overrides={"remote": {"vx": {"axis": "left_y_axis", "full_scale": 5.0}}})
    with pytest.raises(ConfigError, match=r"r1.yaml: remote.omega.sign"):
        load_config(overrides={"remote": {"omega": {"axis": "right_x_axis", "sign": 2, "full_scale": 0.5}}})
    with pytest.raises(ConfigError, match=r"battery.*critical_charge = 30.0 % must be below warning_charge = 20.0"):
        load_config(overrides={"battery": {"critical_charge": 30.0}})


# --- stick driving in the rig ------------------------------------------------------------------------------


def signal(rig: Rig, mode: int, **sticks: float) -> None:
    rig.queue(RemoteSignal(mode, axes(**sticks)))


def drive_sticks(rig: Rig, seconds: float, mode: int = 2, **sticks: float) -> None:
    """The remote's report every 20 ms (50 Hz) for ``seconds``."""
    for _ in range(round(seconds / 0.02)):
        signal(rig, mode, **sticks)
        rig.tick(round(0.02 / DT))


def test_in_mode_2_the_sticks_drive_the_chassis_path_and_host_twists_are_refused():
    rig = ready()
    drive_sticks(rig, 2.0, left_y=1.0)
    assert rig.chassis.commanded_twist == pytest.approx([REMOTE.vx.full_scale, 0.0, 0.0], abs=1e-6)
    assert rig.chassis.driven_by == "remote sticks" and rig.core.remote_mode == 2
    outcome = rig.command(BaseTwist(0.0, 0.5, 0.0, "/cmd_vel"))
    assert not outcome.accepted and "host twist ignored" in outcome.message
    # The sticks fall silent: the base ramps to zero after the twist timeout, as on any twist, and is at rest
    # within the timeout + 0.5 s of the last report (tests/test_e2e_remote.py checks the same on the simulated R1,
    # loosely: its delays are the loaded machine's).
    rig.tick(round(CONFIG.chassis.command_timeout / DT) - 10)
    assert rig.chassis.ramped_twist[0] == pytest.approx(REMOTE.vx.full_scale)
    rig.tick(round(0.5 / DT))
    assert not np.any(rig.chassis.ramped_twist)
    assert not rig.violations, rig.violations[:5]
    # Back in mode 5 the host drives; the change of mode ended the sticks' twist.
    signal(rig, 5)
    rig.tick()
    assert rig.command(BaseTwist(0.3, 0.0, 0.0, "/cmd_vel")).accepted
    rig.tick(round(0.45 / DT))  # within the twist timeout
    assert rig.chassis.ramped_twist == pytest.approx([0.3, 0.0, 0.0])


def test_a_change_of_mode_while_driving_ramps_from_the_current_speed():
    rig = ready()
    for _ in range(round(1.5 / 0.05)):
        rig.queue(BaseTwist(0.5, 0.0, 0.0, "/cmd_vel"))
        rig.tick(round(0.05 / DT))
    assert rig.chassis.ramped_twist[0] == pytest.approx(0.5)
    before = len(rig.chassis_sent)
    drive_sticks(rig, 1.0)  # mode 2, sticks centred: the host's twist ends, the base ramps down, no jump
    speeds = np.array([command.wheel_speed for command in rig.chassis_sent[before - 1:]])
    steps = np.abs(np.diff(speeds, axis=0)).max()
    assert steps <= CONFIG.chassis.acceleration_x * DT * 1.01, f"wheel speed stepped {steps:.4f} m/s in one tick"
    assert not np.any(rig.chassis.ramped_twist)


def test_with_drive_chassis_off_mode_2_sends_nothing_and_mode_5_resumes_from_zero():
    config = load_config(overrides={"remote": {"drive_chassis": False}})
    rig = Rig(config)
    rig.tick(20)
    drive_sticks(rig, 0.3, left_y=1.0)
    sent = len(rig.chassis_sent)
    rig.queue(BaseTwist(0.5, 0.0, 0.0, "/cmd_vel"))
    drive_sticks(rig, 0.5, left_y=1.0)
    assert len(rig.chassis_sent) == sent, "chassis commands were sent in mode 2"
    assert rig.chassis.mode == "remote" and rig.chassis.driven_by == "remote, not commanded"
    outcome = rig.command(BaseTwist(0.5, 0.0, 0.0, "/cmd_vel"))
    assert not outcome.accepted and "host twist ignored" in outcome.message
    drive_sticks(rig, 0.1, mode=5)
    assert len(rig.chassis_sent) > sent
    assert not np.any(rig.chassis_sent[sent].wheel_speed), "did not resume from zero speed"


def test_stick_driving_is_refused_during_a_safe_stop_only_when_a_stick_is_deflected():
    rig = ready()
    rig.plant.set_state_of_charge(CONFIG.battery.critical_charge - 1.0)
    rig.tick(2)
    signal(rig, 2)
    assert rig.tick()[0].accepted, "centred sticks ask for nothing"
    signal(rig, 2, left_y=1.0)
    outcome = rig.tick()[0]
    assert not outcome.accepted and "stick driving refused: battery critical" in outcome.message


# --- the battery -------------------------------------------------------------------------------------------


def reading(charge: float, at: float, voltage: float = 48.0) -> BatteryReading:
    return BatteryReading(voltage, 2.0, charge, at)


def test_battery_levels_latch_and_warnings():
    monitor = BatteryMonitor(BatteryConfig(warning_charge=20.0, critical_charge=10.0, warning_period=60.0,
                                           stale_timeout=5.0))
    assert monitor.assess(None, 0.0) == [] and monitor.status.level == BatteryLevel.MISSING
    missing = monitor.assess(None, 6.0)
    assert [event.level for event in missing] == [Level.WARNING] and "no report" in missing[0].text
    assert monitor.assess(None, 7.0) == [], "the missing battery is reported once"
    assert monitor.assess(reading(50.0, 8.0), 8.0) == [] and monitor.status.level == BatteryLevel.OK
    low = monitor.assess(reading(18.0, 9.0), 9.0)
    assert monitor.status.level == BatteryLevel.LOW and [e.level for e in low] == [Level.WARNING]
    assert monitor.assess(reading(17.9, 30.0), 30.0) == [], "low is warned once, then at the warning period"
    assert len(monitor.assess(reading(17.0, 70.0), 70.0)) == 1
    critical = monitor.assess(reading(9.5, 71.0), 71.0)
    assert monitor.status.critical and monitor.status.level == BatteryLevel.CRITICAL
    assert any(event.level == Level.ERROR for event in critical)
    assert "battery critical: 9.5 %" in monitor.status.reason
    monitor.assess(reading(15.0, 72.0), 72.0)
    assert monitor.status.critical, "between the levels the latch holds"
    # Stale and invalid reports keep the latch and say so; neither is an empty battery.
    stale = monitor.assess(reading(15.0, 72.0), 80.0)
    assert monitor.status.level == BatteryLevel.STALE and monitor.status.critical and "no report for 8.0 s" in \
        stale[0].text
    invalid = monitor.assess(reading(250.0, 81.0), 81.0)
    assert monitor.status.level == BatteryLevel.INVALID and monitor.status.charge == 15.0
    assert "report ignored: charge 250.0 %" in invalid[0].text
    monitor.assess(reading(math.nan, 82.0), 82.0)
    assert monitor.status.level == BatteryLevel.INVALID and monitor.status.critical
    released = monitor.assess(reading(21.0, 83.0), 83.0)
    assert not monitor.status.critical and monitor.status.level == BatteryLevel.OK and monitor.status.reason == ""
    assert any("motion accepted again" in event.text for event in released)


def test_a_stale_battery_alone_stops_nothing():
    rig = ready()
    rig.silent.add("battery")
    rig.tick(round((CONFIG.battery.stale_timeout + 1.0) / DT))
    assert rig.supervisor.battery.status.level == BatteryLevel.STALE
    assert rig.safe("left_arm").value == "ok"
    target = np.add(CONFIG.ready_pose["left_arm"], [0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert rig.command(joint_target(CONFIG, "left_arm", [], list(target), [])).accepted


def test_a_critical_battery_stops_and_holds_refuses_targets_and_releases_above_the_warning_level():
    rig = ready()
    rig.plant.set_state_of_charge(CONFIG.battery.critical_charge - 1.0)
    rig.tick(round(0.5 / DT))
    for group in ("torso", "left_arm", "right_arm", "chassis"):
        assert rig.safe(group).value == "stopped", group
    assert rig.safe("left_gripper").value == "ok", "the grippers stay usable"
    hand = ROBOT.frame_pose(rig.state.q, "left_gripper_link").translation + [0.1, 0.0, 0.0]
    outcomes = [rig.command(pose_request(ROBOT, "left_arm", "base_link", hand, np.zeros(4))),
                rig.command(joint_target(CONFIG, "torso", [], list(CONFIG.ready_pose["torso"]), [])),
                rig.command(BaseTwist(0.3, 0.0, 0.0, "/cmd_vel"))]
    for outcome in outcomes:
        assert not outcome.accepted and "battery critical" in outcome.message, outcome
    drop = rig.hand_z()
    rig.tick(round(1.0 / DT))
    assert abs(rig.hand_z() - drop) < 2e-3, "the arm is held (never dropped)"
    rig.plant.set_state_of_charge(CONFIG.battery.warning_charge - 1.0)
    rig.tick(round(0.5 / DT))
    assert not rig.command(BaseTwist(0.3, 0.0, 0.0, "/cmd_vel")).accepted, "the latch holds below the warning level"
    rig.plant.set_state_of_charge(CONFIG.battery.warning_charge + 1.0)
    rig.tick(round(0.5 / DT))
    assert rig.safe("left_arm").value == "ok"
    assert rig.command(pose_request(ROBOT, "left_arm", "base_link", hand, np.zeros(4))).accepted
    assert rig.command(BaseTwist(0.3, 0.0, 0.0, "/cmd_vel")).accepted
    assert not rig.violations, rig.violations[:5]
