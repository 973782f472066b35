"""The MuJoCo plant in-process: motor law, torque limits, stand, no brakes, grippers, chassis, battery, pushes."""

from __future__ import annotations

import numpy as np
import pytest

from r1_wbc.control.state import ChassisCommand, MotorCommand
from r1_wbc.robot.model import RobotModel
from r1_wbc.sim.config import load_sim_config
from r1_wbc.sim.plant import R1Plant


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture
def plant(robot):
    return R1Plant(robot, load_sim_config())


def _command(p_des, kp=0.0, kd=0.0, t_ff=0.0):
    n = len(p_des)
    return MotorCommand(np.asarray(p_des, float), np.zeros(n), np.full(n, kp), np.full(n, kd), np.full(n, t_ff)
                        if np.isscalar(t_ff) else np.asarray(t_ff, float))


def test_groups_rest_on_their_stand_until_commanded(plant):
    start = {g: plant.joint_feedback(g, 0.0).position for g in ("torso", "left_arm", "right_arm")}
    plant.step(2000)
    for group, pose in start.items():
        assert plant.on_stand(group)
        np.testing.assert_allclose(plant.joint_feedback(group, 0.0).position, pose, atol=1e-4)


def test_zero_torque_lets_an_arm_fall(plant):
    hand_before, _ = plant.body_pose("left_gripper_link")
    plant.set_motor_command("left_arm", _command(plant.joint_feedback("left_arm", 0).position))
    plant.step(500)
    hand_after, _ = plant.body_pose("left_gripper_link")
    assert hand_before[2] - hand_after[2] > 0.05
    # The other arm, still on its stand, stays.
    assert plant.on_stand("right_arm")


def test_motor_law_tracks_and_is_clipped_to_the_torque_limit(plant, robot):
    q = plant.joint_feedback("torso", 0).position
    plant.set_motor_command("torso", _command(q, t_ff=[500.0, 0.0, 0.0, 0.0], kp=0.0))
    plant.step(1)
    applied = plant.joint_feedback("torso", 0).effort
    assert applied[0] == pytest.approx(robot.limits("torso").effort[0])  # 100 Nm, not 500


def test_pd_gains_pull_toward_p_des(plant):
    target = plant.joint_feedback("right_arm", 0).position.copy()
    target[3] += 0.3
    plant.set_motor_command("right_arm", MotorCommand(target, np.zeros(6), np.array([140, 200, 120, 20, 20, 20.0]),
                                                      np.array([10, 50, 5, 1, 1, 0.4]), np.zeros(6)))
    plant.step(2000)
    assert plant.joint_feedback("right_arm", 0).position[3] == pytest.approx(target[3], abs=0.05)


def test_gripper_follows_its_stroke_at_the_configured_speed(plant):
    plant.set_stroke_target("left_gripper", 80.0)
    plant.step(200)  # 0.2 s at 100 mm/s
    assert plant.stroke_mm["left_gripper"] == pytest.approx(20.0, abs=0.2)
    plant.step(1000)
    assert plant.stroke_mm["left_gripper"] == pytest.approx(80.0)
    finger = plant.data.qpos[plant.qpos_adr["left_gripper"]]
    np.testing.assert_allclose(finger, 0.04, atol=1e-4)


def test_steering_is_rate_limited_and_clipped(plant):
    plant.set_chassis_command(ChassisCommand(np.array([2.5, -1.0, 0.5]), np.zeros(3)))
    plant.step(100)  # 0.1 s at 3.1416 rad/s: at most 0.314 rad
    np.testing.assert_allclose(plant.steering, [0.31416, -0.31416, 0.31416], atol=2e-3)
    plant.step(2000)
    np.testing.assert_allclose(plant.steering, [1.5708, -1.0, 0.5], atol=1e-6)


def test_base_moves_by_the_rigid_twist_of_the_modules(plant):
    plant.set_chassis_command(ChassisCommand(np.zeros(3), np.full(3, 1.0)))
    plant.step(50)  # one wheel time constant: 1 - 1/e of the speed
    assert plant.wheel_speed[0] == pytest.approx(1.0 - np.exp(-1.0), abs=0.01)
    plant.step(2950)
    assert plant.base.twist == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)
    assert plant.base.x == pytest.approx(3.0 - 0.05, abs=0.01) and plant.base.y == pytest.approx(0.0, abs=1e-9)
    # Turning in place at 1 rad/s: each module tangent to its circle, folded into ±90° by reversing the wheel.
    plant.base.x = plant.base.y = 0.0
    angles, speeds = [], []
    for x, y in ((0.21516, 0.28), (0.21516, -0.28), (-0.28084, 0.0)):
        angle, speed = np.arctan2(x, -y), np.hypot(x, y)
        if abs(angle) > np.pi / 2:
            angle, speed = angle - np.copysign(np.pi, angle), -speed
        angles.append(angle)
        speeds.append(speed)
    plant.set_chassis_command(ChassisCommand(np.array(angles), np.array(speeds)))
    plant.step(3000)
    assert plant.base.twist == pytest.approx([0.0, 0.0, 1.0], abs=1e-6)


def test_external_wrench_pushes_a_link_for_its_duration(plant):
    q = plant.joint_feedback("left_arm", 0).position
    plant.set_motor_command("left_arm", _command(q, kp=0.0, kd=0.0, t_ff=0.0))
    plant.set_motor_command("torso", _command(plant.joint_feedback("torso", 0).position, kp=500, kd=80))
    with pytest.raises(ValueError, match="unknown link 'hand'"):
        plant.apply_wrench("hand", np.zeros(3), np.zeros(3), 1.0)
    plant.apply_wrench("left_gripper_link", np.array([0.0, 0.0, 200.0]), np.zeros(3), 0.05)
    plant.step(30)
    assert plant.wrenches and np.any(plant.data.xfrc_applied != 0.0)
    plant.step(30)
    assert not plant.wrenches and np.all(plant.data.xfrc_applied == 0.0)


def test_battery_charge_falls_with_use(plant):
    charge, voltage = plant.state_of_charge(), plant.battery_voltage()
    plant.step(2000)
    assert plant.state_of_charge() < charge
    assert plant.battery_voltage() < voltage
