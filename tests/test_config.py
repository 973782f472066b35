"""configs/r1.yaml loads; bad files fail with messages naming the file, the key and the allowed range."""

from __future__ import annotations

import pytest
import yaml

from r1_wbc.robot.config import DEFAULT_CONFIG, ConfigError, load_config
from r1_wbc.robot.model import RobotModel


@pytest.fixture(scope="module")
def model():
    return RobotModel()


def test_default_config_loads(model):
    config = load_config(DEFAULT_CONFIG, model)
    assert config.control_rate_hz == 200
    assert config.left_arm.velocity == [3.0, 3.0, 3.0, 5.0, 5.0, 5.0]
    assert config.left_arm.kp == [140.0, 200.0, 120.0, 20.0, 20.0, 20.0]
    assert config.right_arm.torque == [20.0, 20.0, 9.0, 3.0, 3.0, 3.0]
    assert config.torso.velocity == [1.5] * 4
    # Operational limits narrowed to the A1's documented ranges: J2 0..180 deg, J6 +-105 deg.
    assert config.left_arm.position_upper[1] == pytest.approx(3.1416)
    assert config.left_arm.position_upper[5] == pytest.approx(1.8326)
    assert config.topics.name("control_arm_left") == "/motion_control/control_arm_left"
    assert config.safety.feedback_timeout == 0.05 and config.safety.damped_kp_scale == 0.1


def test_topic_prefix_applies_to_every_name(model):
    config = load_config(DEFAULT_CONFIG, model, overrides={"topics": {"prefix": "/teleoperation"}})
    assert config.topics.name("feedback_torso") == "/teleoperation/hdas/feedback_torso"


def _write(tmp_path, overrides):
    from r1_wbc.robot.config import merge

    data = merge(yaml.safe_load(DEFAULT_CONFIG.read_text()), overrides)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("overrides, key, allowed", [
    ({"control_rate_hz": 5000}, "control_rate_hz", "less than or equal to 1000"),
    ({"control_rate_hz": "fast"}, "control_rate_hz", "valid number"),
    ({"left_arm": {"velocity": [3, 3, -1, 5, 5, 5]}}, "left_arm.velocity[2]", "greater than 0"),
    ({"left_arm": {"velocity": [3, 3, 3, 5, 5, 50]}}, "left_arm.velocity[5]", "allowed range (0, 25.133] rad/s"),
    ({"right_arm": {"torque": [20, 20, 9, 3, 3]}}, "right_arm.torque", "needs 6 values"),
    ({"torso": {"position_upper": [1.8326, 2.5307, 1.5708, 4.0]}}, "torso.position_upper[3]",
     "allowed range [-3.0543, 3.0543] rad"),
    ({"torso": {"position_lower": [2.0, -2.7925, -1.8326, -3.0543]}}, "torso", "must be below position_upper[0]"),
    ({"payloads": {"left_arm": {"mass": 9.0, "com": [0, 0, 0]}}}, "payloads.left_arm.mass", "less than or equal to 5"),
    ({"chassis": {"max_linear_speed": 2.0}}, "chassis.max_linear_speed", "less than or equal to 1.5"),
    ({"chassis": {"tip_over_safety_factor": 0.8}}, "chassis.tip_over_safety_factor", "greater than or equal to 1"),
    ({"chassis": {"steering_edge_tolerance": 1.0}}, "chassis.steering_edge_tolerance",
     "less than or equal to 0.7854"),
    ({"chassis": {"wheel_radius": 0.0}}, "chassis.wheel_radius", "greater than or equal to 0.02"),
    ({"ready_pose": {"left_arm": [1.56, 3.3, -2.54, 0, 0, 0]}}, "ready_pose.left_arm[1]",
     "allowed range [0.0, 3.1416]"),
    ({"safety": {"feedback_timeout": 0.0}}, "safety.feedback_timeout", "greater than 0"),
    ({"safety": {"damped_kp_scale": 1.5}}, "safety.damped_kp_scale", "less than or equal to 1"),
    ({"safety": {"feedback_lost_timeout": 0.04}}, "safety", "must exceed feedback_timeout = 0.05 s"),
    ({"typo_key": 1}, "typo_key", "Extra inputs are not permitted"),
    ({"topics": {"names": {"control_thing": "/x"}}}, "topics", "unknown topic keys ['control_thing']"),
])
def test_bad_values_name_file_key_and_range(tmp_path, model, overrides, key, allowed):
    path = _write(tmp_path, overrides)
    with pytest.raises(ConfigError) as error:
        load_config(path, model)
    message = str(error.value)
    assert str(path) in message and key in message and allowed in message, message


def test_nan_is_refused(tmp_path, model):
    path = _write(tmp_path, {"left_arm": {"kp": [140, float("nan"), 120, 20, 20, 20]}})
    with pytest.raises(ConfigError, match=r"left_arm\.kp\[1\]: Input should be a finite number"):
        load_config(path, model)


def test_unreadable_and_malformed_files(tmp_path, model):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml", model)
    broken = tmp_path / "broken.yaml"
    broken.write_text("left_arm: [1, 2\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_config(broken, model)
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("42\n")
    with pytest.raises(ConfigError, match="scalar.yaml: the top level must be a mapping"):
        load_config(scalar, model)
