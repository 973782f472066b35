"""Gravity and inverse-dynamics feedforward against MuJoCo (an independent engine) and against first principles."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from r1_wbc.control.dynamics import Payload, RigidBodyDynamics
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS, RobotModel
from r1_wbc.sim.config import load_sim_config
from r1_wbc.sim.plant import R1Plant


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture(scope="module")
def plant(robot):
    return R1Plant(robot, load_sim_config())


@pytest.fixture
def dynamics(robot):
    config = load_config(model=robot)
    return RigidBodyDynamics(robot, {g: config.group(g).array("torque") for g in MOTOR_GROUPS})


def _random_pose(robot, plant, rng):
    """A random configuration inside the URDF limits, as (Pinocchio q, MuJoCo qpos, dof map pin→mujoco)."""
    q = robot.neutral()
    qpos = plant.data.qpos.copy()
    dof_map = np.zeros(robot.nv, dtype=int)
    for group, joints in GROUP_JOINTS.items():
        limits = robot.limits(group)
        lower = np.where(np.isfinite(limits.lower), limits.lower, -np.pi)
        upper = np.where(np.isfinite(limits.upper), limits.upper, np.pi)
        values = rng.uniform(lower, upper)
        robot.set_group(q, group, values)
        for name, value, v_index in zip(joints, values, robot.v_index[group]):
            joint = plant.model.joint(name)
            qpos[plant.model.jnt_qposadr[joint.id]] = value
            dof_map[v_index] = plant.model.jnt_dofadr[joint.id]
    return q, qpos, dof_map


def test_gravity_equals_mujoco_bias_forces_at_50_random_poses(robot, plant, dynamics):
    rng = np.random.default_rng(42)
    worst = 0.0
    for _ in range(50):
        q, qpos, dof_map = _random_pose(robot, plant, rng)
        ours = dynamics.gravity(q)
        theirs = plant.bias_torques(qpos)[dof_map]
        worst = max(worst, float(np.abs(ours - theirs).max()))
    assert worst < 1e-6, f"largest gravity difference {worst:.3e} Nm"


def test_torso_pose_changes_the_arm_gravity(robot, dynamics):
    upright = robot.configuration({"left_arm": [1.56, 2.94, -2.54, 0.0, 0.0, 0.0]})
    bent = robot.configuration({"left_arm": [1.56, 2.94, -2.54, 0.0, 0.0, 0.0], "torso": [0.7494, -1.5035, -1.1, 0]})
    arm = robot.v_index["left_arm"]
    assert np.abs(dynamics.gravity(upright)[arm] - dynamics.gravity(bent)[arm]).max() > 0.5


def test_inverse_dynamics_equals_mujoco_inverse(robot):
    # A MuJoCo model of the same URDF without passive terms or constraints: qfrc_inverse = M·a + C·v + g.
    spec = mujoco.MjSpec.from_file(str(robot.urdf_path))
    spec.compiler.fusestatic = False
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    model = spec.compile()
    data = mujoco.MjData(model)
    config = load_config(model=robot)
    dynamics = RigidBodyDynamics(robot, {g: config.group(g).array("torque") for g in MOTOR_GROUPS})
    rng = np.random.default_rng(7)
    dof_map = np.array([model.jnt_dofadr[model.joint(robot.model.names[j]).id]
                        for j in range(1, robot.model.njoints)])
    for _ in range(20):
        q = pin.randomConfiguration(robot.model, np.maximum(robot.model.lowerPositionLimit, -np.pi),
                                    np.minimum(robot.model.upperPositionLimit, np.pi))
        v = rng.uniform(-2.0, 2.0, robot.nv)
        a = rng.uniform(-5.0, 5.0, robot.nv)
        for j in range(1, robot.model.njoints):
            joint = robot.model.joints[j]
            adr = model.jnt_qposadr[model.joint(robot.model.names[j]).id]
            data.qpos[adr] = np.arctan2(q[joint.idx_q + 1], q[joint.idx_q]) if joint.nq == 2 else q[joint.idx_q]
        data.qvel[dof_map] = v
        data.qacc[dof_map] = a
        mujoco.mj_inverse(model, data)
        np.testing.assert_allclose(dynamics.inverse_dynamics(q, v, a), data.qfrc_inverse[dof_map], atol=1e-8)


def test_payload_adds_its_weight_through_the_jacobian(robot, dynamics):
    q = robot.configuration({"torso": [0.7494, -1.5035, -1.1, 0.0], "left_arm": [1.2, 2.0, -1.5, 0.3, 0.4, 0.2]})
    without = dynamics.gravity(q).copy()
    com = np.array([0.05, 0.0, 0.01])
    dynamics.set_payload("left_arm", Payload(2.0, tuple(com)))
    with_payload = dynamics.gravity(q)
    # First principles: a point mass m at p adds J_p(q)^T · (m·g_up) to the joint torques.
    frame = robot.model.getFrameId("left_gripper_link")
    pin.framesForwardKinematics(robot.model, robot.data, q)
    world_point = robot.data.oMf[frame].act(com)
    jacobian = pin.computeFrameJacobian(robot.model, robot.data, q, frame, pin.LOCAL_WORLD_ALIGNED)
    offset = world_point - robot.data.oMf[frame].translation
    point_jacobian = jacobian[:3] - pin.skew(offset) @ jacobian[3:]
    expected = point_jacobian.T @ np.array([0.0, 0.0, 2.0 * 9.81])
    np.testing.assert_allclose(with_payload - without, expected, atol=1e-9)
    dynamics.set_payload("left_arm", Payload())
    np.testing.assert_allclose(dynamics.gravity(q), without, atol=1e-12)


def test_feedforward_beyond_a_limit_is_clamped_and_reported(robot, dynamics):
    tau = np.zeros(robot.nv)
    tau[robot.v_index["left_arm"][1]] = 35.0   # J2 rated 20 Nm
    tau[robot.v_index["torso"][0]] = -150.0     # torso 100 Nm
    sent, clamped = dynamics.group_torques(tau)
    assert sent["left_arm"][1] == 20.0 and sent["torso"][0] == -100.0
    assert clamped == {"left_arm_joint2": (35.0, 20.0), "torso_joint1": (-150.0, -100.0)}


def test_bad_payloads_are_refused():
    with pytest.raises(ValueError, match=r"payload mass 9.0 kg is outside \[0, 5\] kg"):
        Payload(9.0)
    with pytest.raises(ValueError, match="payload com"):
        Payload(1.0, (0.0, float("nan"), 0.0))
