"""The chassis in closed loop with the MuJoCo plant (tests/rig.py): turning on the spot, flips, stops that keep their
path, and the speed and tip-over limits. The truth is the plant's own base twist (``rig.plant.base``)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from rig import CONFIG, ROBOT, Rig, ready

from r1_wbc.base.chassis import ChassisController
from r1_wbc.base.stability import TorqueLimits
from r1_wbc.base.swerve import R1_MODULE_POSITIONS
from r1_wbc.control.commands import BaseTwist, EmergencyStop, joint_target
from r1_wbc.control.dynamics import RigidBodyDynamics
from r1_wbc.control.state import ChassisFeedback
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS

G = 9.81
FLOOR = 0.12375 - 0.09525 - CONFIG.chassis.wheel_radius  # m: the wheel centres' height in base_link, less a radius


def drive(rig: Rig, twist: tuple[float, float, float], seconds: float) -> list[dict[str, np.ndarray]]:
    """Stream ``twist`` at 20 Hz for ``seconds``; per tick: the true, delivered and ramped twists and the set points."""
    return [sample for _ in range(round(seconds / 0.05)) for sample in run(rig, 10, BaseTwist(*twist, "test"))]


def run(rig: Rig, ticks: int, command=None) -> list[dict[str, np.ndarray]]:
    if command is not None:
        rig.queue(command)
    samples = []
    for _ in range(ticks):
        rig.tick()
        sent = rig.chassis_sent[-1]
        samples.append({"true": rig.plant.base.twist.copy(), "delivered": rig.chassis.commanded_twist,
                        "ramped": rig.chassis.ramped_twist, "steering": sent.steering.copy(),
                        "wheel": sent.wheel_speed.copy(), "limited_by": rig.chassis.limited_by})
    return samples


def tip_over_margin(q: np.ndarray) -> tuple[float, np.ndarray]:
    """The allowed acceleration (m/s²) of the centre of mass at ``q``, g·d/(k·h), and the centre of mass (m)."""
    com = pin.centerOfMass(ROBOT.model, ROBOT.model.createData(), q)
    corners = np.array(R1_MODULE_POSITIONS)
    distances = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        edge = (b - a) / np.linalg.norm(b - a)
        distances.append(abs(edge[0] * (com[1] - a[1]) - edge[1] * (com[0] - a[0])))
    return G * min(distances) / (CONFIG.chassis.tip_over_safety_factor * (com[2] - FLOOR)), com


def test_turning_on_the_spot_with_small_corrections_keeps_its_yaw_rate():
    """0.4 rad/s with ±0.02 m/s of x and y corrections every 50 ms: after the ramp, the delivered and the true yaw
    rate never fall below 80 % (a rear module flipping between the ±90° edges made them pulse between 0 and 0.35)."""
    rig = ready()
    rng = np.random.default_rng(7)
    samples = []
    for _ in range(80):  # 4 s
        vx, vy = rng.choice([-0.02, 0.02], size=2)
        samples += run(rig, 10, BaseTwist(vx, vy, 0.4, "test"))
    after_ramp = samples[200:]
    assert min(s["delivered"][2] for s in after_ramp) >= 0.8 * 0.4
    assert min(s["true"][2] for s in after_ramp) >= 0.8 * 0.4
    assert not rig.violations, rig.violations[:5]


def test_a_module_that_flips_leaves_the_others_driving():
    """Sideways at 0.5 m/s, then turning up to 1.2 rad/s: the front-left module is wanted beyond +90° by more than
    the edge tolerance and turns to the other side; the other two wheels keep driving all along."""
    rig = ready()
    drive(rig, (0.0, 0.5, 0.0), 2.0)
    samples = drive(rig, (0.0, 0.5, 1.2), 3.0)
    front_left = np.array([s["steering"][0] for s in samples])
    assert front_left[0] > 1.5 and front_left[-1] < 0.0, "the front-left module did not flip"
    others = np.array([s["wheel"][1:] for s in samples])
    assert np.all(others > 0.1), others.min(axis=0)
    wheel = np.array([s["wheel"][0] for s in samples])
    assert np.abs(np.diff(wheel)).max() < 0.02, "the flipping wheel's set point jumped"
    np.testing.assert_allclose(samples[-1]["true"], [0.0, 0.5, 1.2], atol=0.01)
    assert not rig.violations, rig.violations[:5]


@pytest.mark.parametrize("how", ["zero twist", "timeout", "emergency stop"])
def test_a_stop_keeps_the_path_and_the_wheel_angles(how):
    """Stopping from a curved twist: the ramp keeps the twist's direction all the way down, so every module keeps
    its angle (per-axis ramps turned the curve into another one and swung the wheels by up to 0.26 rad)."""
    rig = ready()
    twist = np.array([0.2, -0.15, 0.3])
    before = drive(rig, tuple(twist), 2.0)[-1]
    np.testing.assert_allclose(before["true"], twist, atol=1e-3)
    if how == "zero twist":
        samples = drive(rig, (0.0, 0.0, 0.0), 1.5)
    elif how == "timeout":
        samples = run(rig, round((CONFIG.chassis.command_timeout + 1.5) / rig.period))
    else:
        samples = run(rig, round(1.5 / rig.period), EmergencyStop("test"))
    assert np.abs(samples[-1]["true"]).max() < 1e-6, "the base did not stop"
    if how != "emergency stop":  # the status counts the silences of a twist stream (0 while zero twists stream)
        assert rig.chassis.command_timeouts == (how == "timeout")
    deviation = max(np.abs(s["steering"] - before["steering"]).max() for s in samples)
    assert deviation <= 0.02, f"the wheels turned by {deviation:.3f} rad while stopping"
    direction = twist / np.linalg.norm(twist)
    for s in samples:
        for key in ("ramped", "delivered", "true"):
            norm = np.linalg.norm(s[key])
            if norm > 1e-3:
                np.testing.assert_allclose(s[key] / norm, direction, atol=0.01, err_msg=key)


def test_a_fast_diagonal_twist_stays_within_the_speed_limit_and_the_tip_over_margin():
    """(1.5, 1.5, 3.0) was clamped per axis to 2.1 m/s with 3 m/s² sideways: now it is held with |v| ≤ 1.5 m/s and
    a centripetal acceleration within the margin of the current pose, along the same path, and the chassis names
    the limit."""
    rig = ready()
    margin, _com = tip_over_margin(rig.state.q)
    outcome = rig.command(BaseTwist(1.5, 1.5, 3.0, "test"))
    assert outcome.accepted and "clamped" in outcome.message
    held = drive(rig, (1.5, 1.5, 3.0), 4.0)[-1]
    np.testing.assert_allclose(held["true"], held["delivered"], atol=1e-3)
    speed, omega = math.hypot(*held["delivered"][:2]), abs(held["delivered"][2])
    assert speed <= 1.5 + 1e-9 and speed * omega <= margin
    np.testing.assert_allclose(held["delivered"] / np.linalg.norm(held["delivered"]),
                               np.array([1.5, 1.5, 3.0]) / math.sqrt(13.5), atol=1e-6)
    assert "tip-over" in held["limited_by"]
    assert not rig.violations, rig.violations[:5]


def test_the_speed_limit_is_on_the_norm_of_the_linear_velocity():
    rig = ready()
    held = drive(rig, (1.5, 1.5, 0.0), 3.0)[-1]["true"]
    np.testing.assert_allclose(held, [1.5 / math.sqrt(2), 1.5 / math.sqrt(2), 0.0], atol=1e-6)


@pytest.mark.parametrize("twist", [(1.5, 0.0, 0.0), (1.5, 1.5, 3.0), (0.0, 1.0, 2.0), (-1.0, 0.3, -2.5)])
def test_the_centre_of_mass_accelerates_within_the_margin(twist):
    """Starting, holding, changing to another twist and stopping: the centre of mass (at r in base_link) accelerates
    at v̇ + ω̇ × r + ω × (v + ω × r), never beyond the tip-over margin (forward at the configured 2.5 m/s² it was)."""
    rig = ready()
    margin, com = tip_over_margin(rig.state.q)
    samples = drive(rig, twist, 3.0) + drive(rig, (0.3, -0.5, 1.0), 3.0) + drive(rig, (0.0, 0.0, 0.0), 3.0)
    twists = np.array([s["ramped"] for s in samples])
    rate = np.gradient(twists, rig.period, axis=0)
    r = com[:2]
    velocity = twists[:, :2] + twists[:, 2:] * np.stack([-np.full(len(twists), r[1]), np.full(len(twists), r[0])], 1)
    acceleration = rate[:, :2] + rate[:, 2:] * np.array([-r[1], r[0]]) \
        + twists[:, 2:] * np.stack([-velocity[:, 1], velocity[:, 0]], axis=1)
    worst = np.linalg.norm(acceleration, axis=1).max()
    assert worst <= margin * 1.01, f"{worst:.3f} m/s² beyond the margin of {margin:.3f} m/s²"
    assert np.abs(samples[-1]["true"]).max() < 1e-6


def test_the_margin_follows_the_pose():
    """Arms stretched forward move the centre of mass up and towards the front side: the margin shrinks, and a twist
    the ready pose allows is slowed by it."""
    chassis = ChassisController(CONFIG, ROBOT)
    ready_pose = ROBOT.configuration({g: np.array(v) for g, v in CONFIG.ready_pose.items()})
    stretched = ready_pose.copy()
    ROBOT.set_group(stretched, "left_arm", np.array([1.56, 1.5, 0.0, 0.0, 0.0, 0.0]))
    ROBOT.set_group(stretched, "right_arm", np.array([-1.56, 1.5, 0.0, 0.0, 0.0, 0.0]))
    feedback = ChassisFeedback(np.zeros(3), np.zeros(3), 0.0)
    margins = {}
    for name, q in (("ready", ready_pose), ("stretched", stretched)):
        chassis.step(feedback, 0.0, 0.005, configuration=q)
        margins[name] = chassis.margin.acceleration
        assert margins[name] == pytest.approx(tip_over_margin(q)[0], rel=1e-6)
    assert margins["stretched"] < 0.9 * margins["ready"]
    # A twist whose centripetal acceleration fits the ready pose's margin but not the stretched one's.
    omega = math.sqrt(0.75 * 0.5 * (margins["ready"] + margins["stretched"]) / 1.1)  # c = ω·(|v| + ω·|r|), v = ω
    for name, q in (("ready", ready_pose), ("stretched", stretched)):
        chassis.command_twist(omega, 0.0, omega, 0.0)
        chassis.step(feedback, 0.0, 0.005, configuration=q)
        scale = np.linalg.norm(chassis.goal) / np.linalg.norm(chassis.target)  # what the ramp heads for
        if name == "ready":
            assert scale == 1.0
        else:
            assert scale < 0.99 and "tip-over" in chassis.limited_by, scale


def _held_arm_while_the_base_accelerates(config) -> tuple[float, float, float]:
    """From rest, drive forward at 1.5 m/s and back to rest, the arms and torso held at the start pose: the largest
    deviation of any held joint from its command (rad), the largest base acceleration the plant felt (m/s²), and
    the largest difference (Nm) between the feedforward sent while the ramp's acceleration was steady and MuJoCo's
    own bias forces under the gravity it applies then (an independent reference for ``g − a_base``)."""
    rig = Rig(config)
    rig.tick(40)
    deviation = felt = difference = 0.0
    for twist in ((1.5, 0.0, 0.0), (0.0, 0.0, 0.0)):
        for _ in range(round(1.5 / 0.05)):
            rig.queue(BaseTwist(*twist, "test"))
            for _ in range(10):
                rig.tick()
                felt = max(felt, float(np.abs(rig.plant.base_acceleration).max()))
                for group in ("torso", "left_arm", "right_arm"):
                    sent = rig.sent[group][-1]
                    deviation = max(deviation, float(np.abs(rig.state.position(group) - sent.p_des).max()))
                ramp = rig.chassis.ramp
                if abs(ramp.acceleration[0]) > 0.5 and abs(np.abs(rig.plant.base_acceleration[0])
                                                           - abs(ramp.acceleration[0])) < 0.02:
                    qpos = rig.plant.data.qpos.copy()
                    bias = rig.plant.bias_torques(qpos)
                    for group in ("left_arm", "right_arm"):
                        reference = bias[rig.plant.dof[group]]
                        difference = max(difference, float(np.abs(rig.sent[group][-1].t_ff - reference).max()))
    return deviation, felt, difference


def test_the_feedforward_carries_the_base_s_acceleration_so_held_arms_stay_put():
    """The arms have no brakes and the plant's arms feel the base accelerate (gravity g − a_base in base_link):
    with the base's commanded acceleration in the feedforward the held joints stay within a third of what they
    deviate without it, and the feedforward matches MuJoCo's own bias forces under the felt gravity."""
    with_term, felt, difference = _held_arm_while_the_base_accelerates(CONFIG)
    without_term, _felt, _difference = _held_arm_while_the_base_accelerates(
        load_config(model=ROBOT, overrides={"base_acceleration_feedforward": False}))
    assert felt > 0.5, f"the base must accelerate noticeably (felt {felt:.2f} m/s²)"
    assert with_term < without_term / 3.0, (with_term, without_term)
    assert difference < 0.3, f"feedforward and MuJoCo's bias forces differ by {difference:.3f} Nm"


BENT = [0.865, -1.694, -1.325, -0.055]  # torso bent forward further than the ready pose (where the IK put it)


def _motor_torque_limits(config) -> np.ndarray:
    """The torque limits (Nm) in Pinocchio's velocity layout, inf for joints without a motor group."""
    limits = np.full(ROBOT.model.nv, np.inf)
    for group in MOTOR_GROUPS:
        limits[ROBOT.v_index[group]] = config.group(group).array("torque")
    return limits


def test_the_torque_margin_is_the_largest_base_acceleration_every_joint_bears():
    """At a bent torso pose with 2 kg in each hand: in every horizontal direction at the margin's acceleration, the
    static torques under the felt gravity g − a (Pinocchio's own gravity on a model copy, an independent path)
    stay within the share of each joint's limit; 2 % beyond it, in the direction that loads the joint that sets the
    margin most, that joint exceeds its share."""
    config = load_config(model=ROBOT, overrides={"payloads": {arm: {"mass": 2.0, "com": [0.0, 0.0, 0.05]}
                                                              for arm in ("left_arm", "right_arm")}})
    dynamics = RigidBodyDynamics.from_config(ROBOT, config)
    q = ROBOT.configuration({**{g: np.array(v) for g, v in config.ready_pose.items()}, "torso": np.array(BENT)})
    share = config.chassis.torque_share
    margin = TorqueLimits(dynamics, share).margin(q)
    assert 0.1 < margin.acceleration < 2.0 and margin.joint, margin
    model = dynamics.model.copy()  # the payloads in its inertias
    data = model.createData()
    gravity = model.gravity.linear.copy()

    def torques(acceleration: np.ndarray) -> np.ndarray:
        model.gravity.linear = gravity - acceleration
        return pin.computeGeneralizedGravity(model, data, q)

    allowed = share * _motor_torque_limits(config)
    for angle in np.linspace(0.0, 2.0 * math.pi, 72, endpoint=False):
        direction = np.array([math.cos(angle), math.sin(angle), 0.0])
        assert np.all(np.abs(torques(margin.acceleration * direction)) <= allowed + 1e-9), angle
    i = ROBOT.model.joints[ROBOT.model.getJointId(margin.joint)].idx_v
    still = torques(np.zeros(3))[i]
    load = np.array([torques(np.eye(3)[0])[i] - still, torques(np.eye(3)[1])[i] - still, 0.0])
    worst = np.sign(still) * load / np.linalg.norm(load)
    assert abs(torques(1.02 * margin.acceleration * worst)[i]) > allowed[i]


def test_a_base_stop_carrying_loads_asks_no_joint_beyond_its_torque_share():
    """1.8 kg in each hand (the plant feels their weight), the torso bent: driving at 0.6 m/s and stopping, the
    feedforward (gravity and the base's acceleration) asks no torso or arm joint for more than
    ``chassis.torque_share`` of its limit (a 3 % allowance for the joints' own small motions); the tip-over margin
    alone let the base start and stop at 1.4 m/s², which asked arm joint 1 for more. The chassis names the torque
    margin as what holds it back."""
    mass = 1.8
    config = load_config(model=ROBOT, overrides={"payloads": {arm: {"mass": mass, "com": [0.0, 0.0, 0.0]}
                                                              for arm in ("left_arm", "right_arm")}})
    rig = Rig(config)
    for link in ("left_gripper_link", "right_gripper_link"):
        rig.plant.apply_wrench(link, np.array([0.0, 0.0, -mass * G]), np.zeros(3), 100.0)
    rig.tick(20)
    assert rig.command(joint_target(config, "torso", [], BENT, [])).accepted
    rig.tick(round(4.0 / rig.period))
    start = {g: len(rig.sent[g]) for g in MOTOR_GROUPS}
    samples = drive(rig, (0.6, 0.0, 0.0), 2.0) + drive(rig, (0.0, 0.0, 0.0), 2.0)
    assert np.abs(samples[-1]["true"]).max() < 1e-6
    assert any("torque margin" in s["limited_by"] for s in samples), {s["limited_by"] for s in samples}
    for group in MOTOR_GROUPS:
        ratio = np.abs([c.t_ff for c in rig.sent[group][start[group]:]]) / config.group(group).array("torque")
        assert ratio.max() <= config.chassis.torque_share + 0.03, \
            f"{GROUP_JOINTS[group][int(ratio.max(axis=0).argmax())]} at {ratio.max():.3f} of its torque limit"
    assert not any("beyond the torque limit" in text for text in rig.event_texts())
    assert not rig.violations, rig.violations[:5]
