"""Live tuning in the core: the configuration as flat values (r1_wbc.robot.tuning) and a running supervised tick that
takes new gains (ramped) and chassis limits (tests/rig.py: the MuJoCo plant on a simulated clock)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
import invariants
from rig import CONFIG, ROBOT, ready

from r1_wbc.control.commands import REMOTE_MODE, BaseTwist, FreeDrive, RemoteSignal, Retune
from r1_wbc.robot.config import ConfigError, load_config, merge, parse_config, read_yaml
from r1_wbc.robot.tuning import LIVE, flatten, retuned, unflatten


def test_flat_values_round_trip_through_yaml_and_the_loader(tmp_path):
    config = parse_config(merge(read_yaml("configs/r1.yaml"), {"topics": {"prefix": "/robot", "names": {
        "odom": "/wheel_odom"}}, "payloads": {"left_arm": {"mass": 1.5, "com": [0.0, 0.0, 0.05]}}}), "test", ROBOT)
    values = flatten(config)
    assert values["left_arm.kp"] == [140.0, 200.0, 120.0, 20.0, 20.0, 20.0]
    assert values["topics.names.odom"] == "/wheel_odom" and values["payloads.left_arm.com"] == [0.0, 0.0, 0.05]
    assert "torso.free_drive_kd" not in values  # an empty list has no leaf: its default restores it
    assert LIVE <= set(values)
    path = tmp_path / "dumped.yaml"
    path.write_text(yaml.safe_dump(unflatten(values), sort_keys=False))
    assert load_config(path, ROBOT) == config


def test_a_change_is_validated_with_the_file_s_messages(tmp_path):
    changed = retuned(CONFIG, {"left_arm.kp": [70.0] * 6, "chassis.max_linear_speed": 0.5}, "parameters", ROBOT)
    assert changed.left_arm.kp == [70.0] * 6 and changed.chassis.max_linear_speed == 0.5
    assert changed.right_arm == CONFIG.right_arm
    for key, bad in (("left_arm.kp", [-1.0] + [1.0] * 5), ("left_arm.kp", [1.0] * 5), ("left_arm.kd", [0.5] * 6),
                     ("left_arm.free_drive_kd", [30.0] * 6), ("chassis.max_linear_speed", 2.0),
                     ("publish.tf_rate_hz", 500.0)):
        file = tmp_path / "bad.yaml"
        section, leaf = key.split(".")
        file.write_text(yaml.safe_dump(merge(read_yaml("configs/r1.yaml"), {section: {leaf: bad}})))
        with pytest.raises(ConfigError) as from_file:
            load_config(file, ROBOT)
        with pytest.raises(ConfigError) as from_change:
            retuned(CONFIG, {key: bad}, "parameters", ROBOT)
        assert str(from_change.value) == str(from_file.value).replace(str(file), "parameters"), key
    with pytest.raises(ConfigError, match="control_rate_hz: fixed while running"):
        retuned(CONFIG, {"control_rate_hz": 100.0}, "parameters", ROBOT)


def test_new_gains_ramp_over_the_gain_ramp_time_without_a_correction():
    rig = ready()
    old = np.array(CONFIG.left_arm.kp)
    kd = np.array(CONFIG.torso.kd)
    config = retuned(CONFIG, {"left_arm.kp": list(old / 2), "torso.kd": list(kd * 0.8)}, "parameters", ROBOT)
    sent_before = len(rig.sent["left_arm"])
    outcome = rig.command(Retune(config, ("left_arm.kp", "torso.kd")))
    assert outcome.accepted and "left_arm.kp" in outcome.message
    ramp = config.safety.gain_ramp_time
    rig.tick(int(1.5 * ramp / rig.period))
    kp = np.array([command.kp for command in rig.sent["left_arm"][sent_before:]])
    times = np.array(rig.stamps["left_arm"][sent_before:]) - rig.stamps["left_arm"][sent_before - 1]
    # Linear in time from the old gains to the new ones, the first command after the change already on the way.
    share = np.clip(times / ramp, 0.0, 1.0)[:, None]
    np.testing.assert_allclose(kp, old + share * (old / 2 - old), atol=1e-9)
    assert 0 < share[0, 0] < 1 and np.all(kp[-1] == old / 2)
    torso_kd = np.array([command.kd for command in rig.sent["torso"][sent_before:]])
    assert np.all(np.diff(torso_kd[:, 0]) <= 0) and np.all(torso_kd[-1] == kd * 0.8)
    assert np.array_equal(rig.sent["right_arm"][-1].kp, CONFIG.right_arm.kp)  # untouched
    # The output guard now bounds kp by the new value; it corrected nothing on the way.
    assert np.array_equal(rig.core.guard.bounds["left_arm"].kp, old / 2)
    assert rig.core.guard.corrected == 0 and not rig.violations


def test_raised_gains_and_free_drive_damping_ramp_up_inside_the_guard_s_bounds():
    rig = ready()
    changes = {"left_arm.kd": [20.0, 60.0, 10.0, 2.0, 2.0, 0.8],
               "left_arm.free_drive_kd": [6.0, 6.0, 3.0, 0.6, 0.6, 0.2],
               "left_arm.kp": [200.0, 250.0, 150.0, 25.0, 25.0, 25.0]}
    config = retuned(CONFIG, changes, "parameters", ROBOT)
    rig.limits = invariants.load_limits(config.model_dump())  # the invariants of the retuned config
    assert rig.command(Retune(config, tuple(changes))).accepted
    rig.tick(int(0.5 * config.safety.gain_ramp_time / rig.period))
    kp = rig.sent["left_arm"][-1].kp
    assert np.all(kp > CONFIG.left_arm.kp) and np.all(kp < changes["left_arm.kp"])  # on the way up
    assert rig.command(FreeDrive("left_arm", True)).accepted
    rig.tick(int(0.7 * config.safety.gain_ramp_time / rig.period))
    assert np.array_equal(rig.sent["left_arm"][-1].kd, changes["left_arm.free_drive_kd"])  # free-drive's damping
    assert rig.command(FreeDrive("left_arm", False)).accepted
    rig.tick()
    assert np.array_equal(rig.sent["left_arm"][-1].kp, changes["left_arm.kp"])
    assert np.array_equal(rig.sent["left_arm"][-1].kd, changes["left_arm.kd"])
    assert rig.core.guard.corrected == 0 and not rig.violations


def test_a_lower_speed_limit_slows_the_base_at_once():
    rig = ready()
    rig.command(BaseTwist(1.0, 0.0, 0.0, "test"))
    for _ in range(40):
        rig.queue(BaseTwist(1.0, 0.0, 0.0, "test"))
        rig.tick(5)
    assert rig.chassis.commanded_twist[0] == pytest.approx(1.0, abs=1e-6)
    config = retuned(CONFIG, {"chassis.max_linear_speed": 0.3, "chassis.acceleration_x": 2.0}, "parameters", ROBOT)
    assert rig.command(Retune(config, ("chassis.max_linear_speed", "chassis.acceleration_x"))).accepted
    assert rig.chassis.target[0] == 0.3
    for _ in range(40):
        rig.queue(BaseTwist(1.0, 0.0, 0.0, "test"))
        rig.tick(5)
    assert rig.chassis.commanded_twist[0] == pytest.approx(0.3, abs=1e-6)
    assert "clamped to [0.3, 0.0, 0.0]" in rig.command(BaseTwist(1.0, 0.0, 0.0, "test")).message
    assert rig.core.guard.corrected == 0 and not rig.violations


def test_a_flipped_stick_sign_and_new_battery_levels_apply_while_running():
    rig = ready()
    sticks = {"left_x_axis": 0.0, "left_y_axis": 1.0, "right_x_axis": 0.0, "right_y_axis": 0.0}
    for _ in range(40):
        rig.queue(RemoteSignal(REMOTE_MODE, sticks))
        rig.tick(4)
    assert rig.chassis.target[0] == pytest.approx(CONFIG.remote.vx.full_scale)
    config = retuned(CONFIG, {"remote.vx.sign": -1}, "parameters", ROBOT)
    assert rig.command(Retune(config, ("remote.vx.sign",))).accepted
    rig.queue(RemoteSignal(REMOTE_MODE, sticks))
    rig.tick()
    assert rig.chassis.target[0] == pytest.approx(-CONFIG.remote.vx.full_scale)
    changes = {"battery.warning_charge": 99.0, "battery.critical_charge": 98.0}
    assert rig.command(Retune(retuned(config, changes, "parameters", ROBOT), tuple(changes))).accepted
    rig.tick(2)
    assert rig.supervisor.battery.status.critical, "the plant's 95 % is below the new critical level"
    with pytest.raises(ConfigError, match="parameters: remote.drive_chassis: fixed while running"):
        retuned(CONFIG, {"remote.drive_chassis": False}, "parameters", ROBOT)
