"""The torso under the IK stays within what its motors can do, in the deterministic in-process rig: a two-handed
reach forward and up loads torso_joint1 up to its static share; the torso must slow down before it, not run into
it. (Until the IK bounded the torso's acceleration and judged a step's load where the torso's motion could come to
rest, the torso was stopped in one tick from 1.3 rad/s, asked 117 Nm of a 100 Nm motor and fell 2 rad, to its joint
limit, in the simulated R1.) Since the IK's QP bounds the static loads itself, none of its steps is refused on the
way (184 were); since the torso's steps are bounded by the acceleration its motors can give it there rather than
its configured limit, its feedforward meets the torque limit in 2 ticks (78 with the configured limit, 127 before
the rows) and it lags its commands by at most 0.02 rad (0.06). Still open (issue 14): the arms' accelerations are
not bounded."""

from __future__ import annotations

import numpy as np
from rig import ROBOT, ready

from r1_wbc.control.commands import pose_request
from r1_wbc.robot.model import GRIPPER_FRAMES, matrix_quaternion

REACH = np.array([0.3, 0.0, 0.3])  # m, both hands, from the ready pose: forward and up


def test_a_two_handed_reach_keeps_the_torso_within_its_torque():
    rig = ready()
    for arm in GRIPPER_FRAMES:
        hand = ROBOT.frame_pose(rig.state.q, GRIPPER_FRAMES[arm]).homogeneous
        request = pose_request(ROBOT, arm, "base_link", hand[:3, 3] + REACH, np.array(matrix_quaternion(hand[:3, :3])))
        assert rig.command(request).accepted
    limit = rig.config.group("torso").array("torque")
    index = ROBOT.v_index["torso"]
    worst_error, worst_load, clamped = 0.0, 0.0, 0
    for _ in range(600):  # 3 s
        rig.tick()
        clamped += any(joint.startswith("torso") for joint in rig.controller.clamped_joints)
        error = np.abs(rig.state.position("torso") - rig.sent["torso"][-1].p_des).max()
        load = np.abs(rig.controller.dynamics.gravity(rig.state.q)[index]) / limit
        worst_error, worst_load = max(worst_error, error), max(worst_load, float(load.max()))
    assert worst_error < 0.15, f"the torso fell behind its commands by {worst_error:.3f} rad"
    assert worst_load < 0.85, f"the torso's static load reached {worst_load:.0%} of its torque limit"
    assert clamped <= 5, f"the torso's feedforward was clamped at its torque limit in {clamped} ticks"
    for arm, hand in rig.controller.ik_status(rig.now).hands.items():
        assert hand.position_error < 2e-3, f"{arm} ended {hand.position_error * 1e3:.1f} mm short: {hand.reason}"
    assert not rig.violations, rig.violations[:5]
