"""The whole-body IK on its own (placo): reaching, limits, self-collision margin, and the status it reports.

Collision distances are checked with Pinocchio and coal, independently of placo.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from r1_wbc.control.ik import SPHERE_CHAINED_LINKS, WholeBodyIK, sphere_chained_urdf
from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS, REPO_ROOT, RobotModel

CONFIG = load_config()
READY = {g: np.array(v) for g, v in CONFIG.ready_pose.items()}


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture
def ik(robot):
    solver = WholeBodyIK(robot, CONFIG, 1.0 / CONFIG.control_rate_hz)
    solver.reset(READY)
    return solver


def _positions(ik):
    return {g: np.array([ik.robot.get_joint(j) for j in GROUP_JOINTS[g]]) for g in MOTOR_GROUPS}


def _min_distance(robot, q):
    geometry = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
    for a, b in json.loads((REPO_ROOT / "urdf" / "collisions.json").read_text()):
        geometry.addCollisionPair(pin.CollisionPair(geometry.getGeometryId(f"{a}_0"), geometry.getGeometryId(f"{b}_0")))
    data = pin.GeometryData(geometry)
    pin.computeDistances(robot.model, robot.model.createData(), geometry, data, q)
    return min(r.min_distance for r in data.distanceResults)


def test_reaches_the_pose_of_another_configuration(robot, ik):
    arm_q = READY["left_arm"] + np.array([-0.4, -0.3, 0.5, 0.3, 0.4, -0.2])
    target = robot.frame_pose(robot.configuration({**READY, "left_arm": arm_q}), "left_gripper_link").homogeneous
    ik.set_hand_target("left_arm", target)
    for _ in range(400):
        ik.step()
    position_error, orientation_error = ik.hand_error("left_arm")
    assert position_error < 5e-4 and orientation_error < 2e-3
    assert ik.status().hands["left_arm"].reason == ""


def test_every_step_stays_inside_joint_and_velocity_limits(ik):
    target = ik.hand_pose("right_arm").copy()
    target[:3, 3] += [1.5, -1.0, 0.5]  # far out of reach
    ik.set_hand_target("right_arm", target)
    previous = _positions(ik)
    dt = 1.0 / CONFIG.control_rate_hz
    for _ in range(300):
        ik.step()
        now = _positions(ik)
        for group in MOTOR_GROUPS:
            limits = CONFIG.group(group)
            assert np.all(now[group] >= np.array(limits.position_lower) - 1e-6)
            assert np.all(now[group] <= np.array(limits.position_upper) + 1e-6)
            assert np.all(np.abs(now[group] - previous[group]) <= np.array(limits.velocity) * dt * (1 + 1e-6))
        previous = now
    hand = ik.status().hands["right_arm"]
    assert hand.position_error > 0.5
    assert hand.reason == "out of reach" or hand.reason.startswith(("joint limit", "torque limit")), hand.reason


def _static_share_ratios(robot: RobotModel, positions: dict[str, np.ndarray]) -> np.ndarray:
    """|g_i(q)| / (share·τ_max,i) for every torso and arm joint, by Pinocchio on the URDF (not placo's model)."""
    gravity = pin.computeGeneralizedGravity(robot.model, robot.data, robot.configuration(positions))
    ratios = []
    for group in MOTOR_GROUPS:
        share = CONFIG.ik.torso_static_torque_share if group == "torso" else CONFIG.ik.arm_static_torque_share
        ratios.append(np.abs(gravity[robot.v_index[group]]) / (share * np.array(CONFIG.group(group).torque)))
    return np.concatenate(ratios)


def _lean_far_forward(robot: RobotModel, ik: WholeBodyIK) -> tuple[float, float]:
    """The left hand sent 0.9 m forward and 0.5 m down for 600 steps: the largest static load over its share on the
    way, and where the hand ends (m from the target)."""
    target = ik.hand_pose("left_arm").copy()
    target[:3, 3] += [0.9, 0.0, -0.5]
    ik.set_hand_target("left_arm", target)
    worst = 0.0
    for _ in range(600):
        worst = max(worst, float(_static_share_ratios(robot, ik.step()).max()))
    return worst, ik.status().hands["left_arm"].position_error


def test_the_ik_keeps_every_static_load_within_its_share_of_the_torque_limit(robot, ik):
    """A target far forward and low, which the hand can only approach by leaning the torso out: the torso leans until
    its pitch joints' static loads reach their share (ik.torso_static_torque_share of the limit) and no further, to
    first order (the QP's static-load rows; the controller's guard checks the exact loads). With ``static_loads``
    off the same steps reach the target within 9 mm by a lean whose static load is 2.3 × its share, 1.6 × the
    motor's torque limit."""
    worst, error = _lean_far_forward(robot, ik)
    assert error > 0.1, "the premise: a target beyond what the shares allow"
    assert ik.status().hands["left_arm"].reason.startswith("torque limit"), ik.status().hands["left_arm"].reason
    assert 0.98 < worst < 1.01, f"the largest static load was {worst:.3f} × its share"
    unbounded = WholeBodyIK(robot, load_config(model=robot, overrides={"ik": {"static_loads": False}}),
                            1.0 / CONFIG.control_rate_hz)
    unbounded.reset(READY)
    worst, error = _lean_far_forward(robot, unbounded)
    assert worst > 2.0 and error < 0.01, f"without the rows: {worst:.3f} × the share, {error * 1e3:.1f} mm off"


def test_a_hand_driven_into_the_chest_stops_at_the_margin(robot, ik):
    chest = robot.frame_pose(robot.configuration(READY), "torso_link4").translation + [0.0, 0.0, 0.15]
    target = ik.hand_pose("left_arm").copy()
    target[:3, 3] = chest
    ik.set_hand_target("left_arm", target)
    worst = np.inf
    for k in range(600):
        ik.step()
        if k % 10 == 0:
            worst = min(worst, _min_distance(robot, robot.configuration(_positions(ik))))
    assert worst >= CONFIG.ik.collision_margin - 1e-4, f"came within {worst * 1e3:.2f} mm"
    assert ik.status().hands["left_arm"].reason.startswith("self-collision")


def test_a_hand_without_target_keeps_its_pose_while_the_other_reaches(ik):
    still = ik.hand_pose("right_arm").copy()
    target = ik.hand_pose("left_arm").copy()
    target[:3, 3] += [0.2, 0.1, 0.2]
    ik.set_hand_target("left_arm", target)
    for _ in range(300):
        ik.step()
    np.testing.assert_allclose(ik.hand_pose("right_arm"), still, atol=1e-4)


def test_an_external_group_follows_what_it_is_given(ik):
    torso = READY["torso"] + np.array([0.05, -0.05, 0.05, 0.1])
    ik.set_external("torso", torso)
    target = ik.hand_pose("left_arm").copy()
    target[:3, 3] += [0.0, 0.0, 0.1]
    ik.set_hand_target("left_arm", target)
    for _ in range(100):
        ik.step()
    np.testing.assert_allclose(_positions(ik)["torso"], torso, atol=1e-9)


def test_a_hand_found_inside_a_collision_margin_is_moved_out_instead_of_failing(robot, ik):
    """A joint move may end with the gripper inside the torso's collision cylinder (joint moves are not refused for
    it: the way back to ready dips into the primitives). A hand target from there: the IK moves the pair out at
    its recovery speed, never deeper, and the hand reaches its target, where every step used to fail ("Infeasible
    QP": the margin cannot be reached in one step). Distances by Pinocchio and coal."""
    inside = {**READY, "left_arm": np.array([1.505, 3.009, -2.35, 0.365, -0.173, 0.119])}
    ik.reset(inside)
    start = _min_distance(robot, robot.configuration(inside))
    assert start < -0.03, f"the premise: the gripper inside the torso's primitive ({start:.4f} m)"
    target = ik.hand_pose("left_arm").copy()
    target[:3, 3] += [0.1, 0.1, 0.0]  # forward and out, clear of the torso
    ik.set_hand_target("left_arm", target, position_only=True)
    distances = []
    for _ in range(round(5.0 * CONFIG.control_rate_hz)):  # 5.3 cm to the margin at 2 cm/s
        ik.step()
        distances.append(_min_distance(robot, robot.configuration(_positions(ik))))
    assert min(distances) >= start - 1e-4, "no pair went deeper"
    assert distances[-1] >= CONFIG.ik.collision_margin - 1e-4, f"out to the margin: {distances[-1]:.4f} m"
    assert ik.hand_error("left_arm")[0] < 2e-3


def test_a_hand_brought_to_its_own_upper_arm_keeps_the_margin_to_it(robot, ik):
    """The left gripper sent to 5 cm beside its own upper arm (a folded elbow and a bent wrist reach there): the
    IK keeps the collision margin between the gripper's primitive and the upper arm's (coal, the pair alone)."""
    ready = robot.configuration(READY)
    shoulder, elbow = (robot.frame_pose(ready, f"left_arm_link{k}").translation for k in (2, 3))
    target = ik.hand_pose("left_arm").copy()
    target[:3, 3] = shoulder + 0.3 * (elbow - shoulder) + [0.0, 0.05, 0.0]
    ik.set_hand_target("left_arm", target, position_only=True)
    own_arm = SelfCollisions(robot, [("left_gripper_link", "left_arm_link2")])
    worst = np.inf
    for k in range(1500):
        ik.step()
        if k % 10 == 0:
            worst = min(worst, own_arm.closest(robot.configuration(_positions(ik)))[0])
    assert worst >= CONFIG.ik.collision_margin - 1e-4, f"the gripper came within {worst * 1e3:.2f} mm of link 2"
    assert worst < CONFIG.ik.collision_margin + 0.005, f"premise: the margin is what holds the hand ({worst:.4f} m)"


def test_the_ik_sees_each_gripper_as_a_row_of_balls_that_covers_its_cylinder():
    """The IK's collision model (placo's, from :func:`sphere_chained_urdf`) has each gripper's cylinder as balls on its
    axis at most r apart that contain every point of it, rims and flat ends included (so the margin the IK keeps to
    the balls it keeps to coal's cylinder of the URDF), and stand no more than 0.12·r proud of its side."""
    robot = RobotModel()
    ik = WholeBodyIK(robot, CONFIG, 0.005)
    model = ik.robot.collision_model
    text = robot.urdf_path.read_text()
    assert sphere_chained_urdf(text, ()).count("<cylinder") == text.count("<cylinder")
    urdf_geometry = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
    for link in SPHERE_CHAINED_LINKS:
        balls = [g for g in model.geometryObjects if g.name.rsplit("_", 1)[0] == link]
        assert len(balls) > 2 and all(type(g.geometry).__name__ == "Sphere" for g in balls), [g.name for g in balls]
        cylinder = urdf_geometry.geometryObjects[urdf_geometry.getGeometryId(f"{link}_0")]
        radius, half = float(cylinder.geometry.radius), float(cylinder.geometry.halfLength)
        ball_radius = float(balls[0].geometry.radius)
        centres = np.array([cylinder.placement.actInv(g.placement).translation for g in balls])  # cylinder frame
        assert np.allclose(centres[:, :2], 0.0, atol=1e-9) and all(g.geometry.radius == ball_radius for g in balls)
        assert np.diff(np.sort(centres[:, 2])).max() <= radius + 1e-9
        def outside(points):  # how far each point lies outside the union of the balls (negative: inside)
            return np.min(np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2), axis=1) - ball_radius
        angle, height = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(-half, half, 101))
        side = np.stack([radius * np.cos(angle).ravel(), radius * np.sin(angle).ravel(), height.ravel()], axis=1)
        rho, angle = np.meshgrid(np.linspace(0.0, radius, 10), np.linspace(0, 2 * np.pi, 24))
        ends = np.concatenate([np.stack([(rho * np.cos(angle)).ravel(), (rho * np.sin(angle)).ravel(),
                                         np.full(rho.size, z)], axis=1) for z in (-half, half)])
        assert outside(side).max() <= 1e-9 and outside(ends).max() <= 1e-9
        assert ball_radius - radius <= 0.12 * radius
