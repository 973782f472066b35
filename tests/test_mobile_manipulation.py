"""Whole-body mobile manipulation in the deterministic in-process rig: hand targets in odom, the base in the IK
(``/r1_wbc/base_follows_hands``), and a hand held still in the world while the base drives.

Ground truth is the simulator's own base pose (:class:`r1_wbc.sim.base.BasePose`, integrated from its wheels) composed
with the forward kinematics of the fed-back joints; the controller knows the base only from its odometry."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from rig import ROBOT, Rig, ready

from r1_wbc.control.commands import BaseFollowsHands, BaseTwist, HoldInWorld, pose_request
from r1_wbc.control.controller import Mode
from r1_wbc.robot.model import GRIPPER_FRAMES, matrix_quaternion, planar_pose

DT = 1.0 / 200.0
STREAM_EVERY = 10  # ticks between hand targets (20 Hz)


def true_hand(rig: Rig, arm: str = "left_arm") -> np.ndarray:
    """The hand's pose in the world (4×4): the simulator's base pose times the FK of the measured joints."""
    base = rig.plant.base
    return planar_pose(base.x, base.y, base.yaw) @ ROBOT.frame_pose(rig.state.q, GRIPPER_FRAMES[arm]).homogeneous


def errors(pose: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Position (m) and orientation (rad) error of ``pose`` against ``target``."""
    return (float(np.linalg.norm(pose[:3, 3] - target[:3, 3])),
            float(np.linalg.norm(pin.log3(pose[:3, :3].T @ target[:3, :3]))))


def far_target(rig: Rig) -> np.ndarray:
    """The left hand's pose 1 m further forward, in odom (which starts where the base stands)."""
    target = true_hand(rig)
    target[0, 3] += 1.0
    return target


def stream(rig: Rig, target: np.ndarray, seconds: float) -> None:
    """``target`` (odom) sent to the left hand at 20 Hz for ``seconds`` of the rig's clock."""
    request = pose_request(ROBOT, "left_arm", "odom", target[:3, 3], np.array(matrix_quaternion(target[:3, :3])))
    for tick in range(round(seconds / DT)):
        if tick % STREAM_EVERY == 0:
            rig.queue(request)
        rig.tick()


def test_a_hand_target_in_odom_beyond_reach_moves_the_base_when_it_follows_hands():
    rig = ready()
    assert rig.command(BaseFollowsHands(True)).accepted
    target = far_target(rig)
    stream(rig, target, 8.0)
    position, orientation = errors(true_hand(rig), target)
    assert position < 5e-3 and orientation < np.radians(1.5), (position, np.degrees(orientation))
    base = rig.plant.base
    assert base.x > 0.5, f"the base should have carried the hand most of the way, moved {base.x:.3f} m"
    assert rig.chassis_sent and not rig.violations, rig.violations[:5]  # every chassis command within its limits
    assert rig.core.guard.corrected == 0, "the controller, not the guard, keeps the commands inside the limits"


def test_when_the_hand_targets_stop_the_base_stops_with_them():
    rig = ready()
    assert rig.command(BaseFollowsHands(True)).accepted
    stream(rig, far_target(rig), 1.5)
    assert np.hypot(*rig.chassis.ramped_twist[:2]) > 0.05, "the base should be under way"
    rig.tick(round(1.5 / DT))  # the stream is silent: the base ramps to rest after the command timeout
    assert not np.any(rig.chassis.ramped_twist), rig.chassis.ramped_twist
    x = rig.plant.base.x
    rig.tick(round(1.0 / DT))
    assert abs(rig.plant.base.x - x) < 1e-4, "the base must stay put once the hand targets stop"


def test_without_base_motion_a_far_target_leaves_the_base_still_and_is_out_of_reach():
    rig = ready()
    stream(rig, far_target(rig), 4.0)
    base = rig.plant.base
    assert np.hypot(base.x, base.y) < 1e-3 and abs(base.yaw) < 1e-3, (base.x, base.y, base.yaw)
    reason = rig.controller.ik_status(rig.now).hands["left_arm"].reason
    assert reason, "the far target must be reported as not reached"
    assert not any(rig.chassis_sent[-1].wheel_speed), "no wheel turns"


class DeadlineTicks:
    """Tick periods as an absolute-deadline loop has them: each tick wakes a random lateness after its deadline
    (exponential, mean ``mean_lateness`` s), so a period is ``DT + e_n − e_(n−1)``: a little early or late, never
    drifting (the lateness of the loop thread over ROS is some 0.1–1 ms). A tick later than a period skips the
    deadlines it passed, as the loop does, so the next one counts from the deadline after it."""

    def __init__(self, mean_lateness: float, seed: int = 0) -> None:
        self.rng, self.mean, self.lateness = np.random.default_rng(seed), mean_lateness, 0.0

    def __call__(self, rig: Rig) -> None:
        lateness = self.rng.exponential(self.mean) if self.mean > 0.0 else 0.0
        rig.tick(period=DT + lateness - self.lateness)
        self.lateness = lateness % DT


@pytest.mark.parametrize("mean_lateness", [0.0, 0.5e-3], ids=["steady-ticks", "deadline-jitter"])
def test_a_hand_held_in_the_world_stays_while_the_base_turns_and_drives(mean_lateness):
    """The held hand stays within 1 cm and 2° of its pose in the world, and the torso's feedforward stays inside its
    torque limit: with the ticks' periods jittering as a deadline loop's do too (before each IK step took the base
    where it stood at the step's own time, and a tick a little early took no step and the next two, that jitter
    became the IK's acceleration: the torso's feedforward was clipped at its limit in 13 episodes and the hand
    ended 11 mm off; over ROS 25–93 mm)."""
    tick = DeadlineTicks(mean_lateness)
    rig = ready()
    hand = ROBOT.frame_pose(rig.state.q, GRIPPER_FRAMES["left_arm"]).homogeneous
    # The hand out in front first (at the ready pose it hangs beside the lower torso, which a turn sweeps it into)
    out = pose_request(ROBOT, "left_arm", "base_link", hand[:3, 3] + [0.3, 0.0, 0.3],
                       np.array(matrix_quaternion(hand[:3, :3])))
    assert rig.command(out).accepted
    rig.tick(round(4.0 / DT))
    held = true_hand(rig)
    assert rig.command(HoldInWorld("left_arm", True)).accepted
    worst = [0.0, 0.0]
    clamped: set[str] = set()

    def step() -> None:
        tick(rig)
        worst[:] = np.maximum(worst, errors(true_hand(rig), held))
        clamped.update(rig.controller.clamped_joints)

    def drive(twist: tuple[float, float, float], done) -> None:
        for count in range(round(12.0 / DT)):
            if done():
                break
            if count % 4 == 0:  # 50 Hz, as a joystick node publishes /cmd_vel
                rig.queue(BaseTwist(*twist, "/cmd_vel"))
            step()
        else:
            raise AssertionError(f"the base did not get there: {rig.plant.base}, {rig.chassis.limited_by!r}")
        for count in range(round(1.5 / DT)):  # stop, and let it settle
            if count % 4 == 0:
                rig.queue(BaseTwist(0.0, 0.0, 0.0, "/cmd_vel"))
            step()

    base = rig.plant.base
    drive((0.0, 0.0, -0.4), lambda: base.yaw <= -np.pi / 2)
    x, y = base.x, base.y
    drive((0.2, 0.0, 0.0), lambda: np.hypot(base.x - x, base.y - y) >= 0.3)
    assert base.yaw <= -np.pi / 2 and np.hypot(base.x - x, base.y - y) >= 0.3
    assert worst[0] < 0.01 and worst[1] < np.radians(2.0), f"{worst[0] * 1e3:.1f} mm, {np.degrees(worst[1]):.2f} deg"
    assert not clamped, f"feedforward clipped at the torque limit on {sorted(clamped)}"
    assert rig.controller.modes["left_arm"] == Mode.IK and "left_arm" in rig.controller.held_in_world
    assert not rig.violations, rig.violations[:5]
    assert rig.core.guard.corrected == 0


def test_a_held_hand_that_cannot_follow_holds_the_base_back_and_says_why():
    rig = ready()  # the hand hangs beside the lower torso: a left turn sweeps it into torso_link1
    assert rig.command(HoldInWorld("left_arm", True)).accepted
    held = rig.controller.hand_targets["left_arm"].pose
    asked, reasons, worst = 0.4 * 8.0, set(), 0.0
    for tick in range(round(8.0 / DT)):
        if tick % 4 == 0:
            rig.queue(BaseTwist(0.0, 0.0, 0.4, "/cmd_vel"))
        rig.tick()
        reasons.add(rig.chassis.limited_by.split(":")[0])
        worst = max(worst, errors(true_hand(rig), held)[0])
    assert rig.plant.base.yaw < 0.6 * asked, f"the base turned {rig.plant.base.yaw:.2f} rad of {asked:.1f} asked"
    assert "hold in world" in reasons, reasons
    assert worst < 0.04, f"the held hand was {worst * 1e3:.1f} mm off"


def test_hold_in_world_ends_where_the_hand_is():
    rig = ready()
    assert rig.command(HoldInWorld("left_arm", True)).accepted
    assert rig.controller.hand_targets["left_arm"].frame == "odom"
    outcome = rig.command(HoldInWorld("left_arm", False))
    assert outcome.accepted and "held in base_link" in outcome.message, outcome.message
    assert rig.controller.hand_targets["left_arm"].frame == "base_link"
    assert "left_arm" not in rig.controller.held_in_world
