"""The MuJoCo plant in-process: motor law, torque limits, stand, no brakes, grippers, chassis, battery, pushes; and
the simulator's own swerve base (r1_wbc.sim.base) against checks of its own: tangent modules turn the base in
place, parallel ones translate it, the least-squares twist agrees with a generic solver, the pose follows the arc."""

from __future__ import annotations

import numpy as np
import pytest

from r1_wbc.robot.model import RobotModel
from r1_wbc.sim.base import BasePose, RigidFit, SwerveBase, module_positions
from r1_wbc.sim.config import ChassisPhysics, load_sim_config
from r1_wbc.sim.driver_values import ModuleTargets, MotorTarget
from r1_wbc.sim.plant import R1Plant


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture
def plant(robot):
    return R1Plant(robot, load_sim_config())


def _command(p_des, kp=0.0, kd=0.0, t_ff=0.0):
    n = len(p_des)
    return MotorTarget(np.asarray(p_des, float), np.zeros(n), np.full(n, kp), np.full(n, kd), np.full(n, t_ff)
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
    plant.set_motor_command("right_arm", MotorTarget(target, np.zeros(6), np.array([140, 200, 120, 20, 20, 20.0]),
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
    plant.set_chassis_command(ModuleTargets(np.array([2.5, -1.0, 0.5]), np.zeros(3)))
    plant.step(100)  # 0.1 s at 3.1416 rad/s: at most 0.314 rad
    np.testing.assert_allclose(plant.chassis.steering, [0.31416, -0.31416, 0.31416], atol=2e-3)
    plant.step(2000)
    np.testing.assert_allclose(plant.chassis.steering, [1.5708, -1.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(plant.data.qpos[plant.qpos_adr["steering"]], plant.chassis.steering)


def test_wheels_lag_their_set_point_and_the_base_drives_straight(plant):
    plant.set_chassis_command(ModuleTargets(np.zeros(3), np.full(3, 1.0)))
    plant.step(50)  # one wheel time constant: 1 - 1/e of the speed
    assert plant.chassis.wheel_speed[0] == pytest.approx(1.0 - np.exp(-1.0), abs=1e-3)
    plant.step(2950)
    assert plant.base.twist == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)
    # 3 s at 1 m/s less the lag's 50 ms
    assert plant.base.x == pytest.approx(3.0 - 0.05, abs=0.01) and plant.base.y == pytest.approx(0.0, abs=1e-9)
    wheel_rate = plant.data.qvel[plant.dof["wheels"]]
    np.testing.assert_allclose(wheel_rate, plant.chassis.wheel_speed / plant.config.chassis.wheel_radius)


# --- the swerve base (r1_wbc.sim.base) ----------------------------------------------------------------------

# INTERFACE.md section 5: front-left, front-right, rear steering axes in base_link (m).
DOCUMENTED_MODULES = np.array([[0.21516, 0.28], [0.21516, -0.28], [-0.28084, 0.0]])


def _settled(base: SwerveBase, targets: ModuleTargets, seconds: float = 3.0, dt: float = 0.001) -> SwerveBase:
    base.set_targets(targets)
    for _ in range(round(seconds / dt)):
        base.step(dt)
    return base


def test_module_positions_come_from_the_urdf(robot):
    np.testing.assert_allclose(module_positions(robot), DOCUMENTED_MODULES, atol=1e-9)


@pytest.mark.parametrize("omega", [1.0, -0.6])
def test_tangent_modules_turn_the_base_in_place_at_the_commanded_rate(robot, omega):
    """Each module perpendicular to its radius, at speed ω·|r| (folded into ±90° by reversing the wheel)."""
    angles, speeds = [], []
    for x, y in DOCUMENTED_MODULES:
        angle, speed = np.arctan2(omega * x, -omega * y), abs(omega) * np.hypot(x, y)
        if abs(angle) > np.pi / 2:
            angle, speed = angle - np.copysign(np.pi, angle), -speed
        angles.append(angle)
        speeds.append(speed)
    base = _settled(SwerveBase(module_positions(robot), ChassisPhysics()), ModuleTargets(np.array(angles),
                                                                                         np.array(speeds)))
    assert base.pose.twist == pytest.approx([0.0, 0.0, omega], abs=1e-9)
    before = (base.pose.x, base.pose.y, base.pose.yaw)
    for _ in range(500):
        base.step(0.001)
    assert (base.pose.x, base.pose.y) == pytest.approx(before[:2], abs=1e-9)  # base_link's origin stays put
    assert np.remainder(base.pose.yaw - before[2] - 0.5 * omega + np.pi, 2 * np.pi) - np.pi == pytest.approx(
        0.0, abs=1e-9)


@pytest.mark.parametrize("heading", [0.0, 0.7, -np.pi / 2])
def test_parallel_modules_translate_the_base(robot, heading):
    base = _settled(SwerveBase(module_positions(robot), ChassisPhysics()),
                    ModuleTargets(np.full(3, heading), np.full(3, 0.8)))
    assert base.pose.twist == pytest.approx([0.8 * np.cos(heading), 0.8 * np.sin(heading), 0.0], abs=1e-9)
    start = (base.pose.x, base.pose.y)
    for _ in range(1000):
        base.step(0.001)
    assert (base.pose.x - start[0], base.pose.y - start[1]) == pytest.approx(
        (0.8 * np.cos(heading), 0.8 * np.sin(heading)), abs=1e-9)
    assert base.pose.yaw == pytest.approx(0.0, abs=1e-12)


def test_the_twist_is_the_least_squares_fit_of_disagreeing_modules(robot):
    """Against a generic least-squares solve of v_i = v + ω·(−y_i, x_i), for module velocities that no rigid
    motion explains (one wheel slipping, modules still steering)."""
    rng = np.random.default_rng(1)
    positions = module_positions(robot)
    for _ in range(20):
        velocities = rng.normal(0.0, 1.0, (3, 2))
        rows = np.vstack([np.column_stack([np.ones(3), np.zeros(3), -positions[:, 1]]),
                          np.column_stack([np.zeros(3), np.ones(3), positions[:, 0]])])
        expected, *_ = np.linalg.lstsq(rows, np.concatenate([velocities[:, 0], velocities[:, 1]]), rcond=None)
        np.testing.assert_allclose(RigidFit(positions).twist(velocities), expected, atol=1e-12)


def test_steering_is_held_in_its_range_and_rate(robot):
    base = SwerveBase(module_positions(robot), ChassisPhysics())
    base.set_targets(ModuleTargets(np.array([2.0, -3.0, 0.2]), np.zeros(3)))
    base.step(0.1)  # at most 0.31416 rad in 0.1 s
    np.testing.assert_allclose(base.steering, [0.31416, -0.31416, 0.2], atol=1e-9)
    _settled(base, ModuleTargets(np.array([2.0, -3.0, 0.2]), np.zeros(3)))
    np.testing.assert_allclose(base.steering, [1.5708, -1.5708, 0.2], atol=1e-9)


def test_the_pose_follows_the_arc_of_a_constant_twist():
    """v = 1 m/s forward turning at 1 rad/s: a circle of radius 1 m about (0, 1); after π s the base is at (0, 2)
    facing back, in one step or in many."""
    for steps in (1, 1000):
        pose = BasePose()
        for _ in range(steps):
            pose.advance(np.array([1.0, 0.0, 1.0]), np.pi / steps)
        assert (pose.x, pose.y, abs(pose.yaw)) == pytest.approx((0.0, 2.0, np.pi), abs=1e-9)
    pose = BasePose(yaw=np.pi / 2)
    pose.advance(np.array([0.0, 0.5, 0.0]), 2.0)  # sideways (base y) while facing world +y: world −x
    assert (pose.x, pose.y) == pytest.approx((-1.0, 0.0), abs=1e-12)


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
