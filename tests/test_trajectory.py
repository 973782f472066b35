"""Ruckig wrappers: joint moves and pose smoothing respect their limits, arrive, and stay continuous."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ruckig import ControlInterface, InputParameter, Ruckig, Synchronization, Trajectory

from r1_wbc.control.trajectory import JointMotion, PoseSmoother, position_range

DT = 0.005
V = np.array([3.0, 3.0, 3.0, 5.0, 5.0, 5.0])
A = 1.5 * V
J = 1.5 * V
LOWER, UPPER = np.full(6, -2.0), np.full(6, 2.0)


def _run(motion: JointMotion, limit: int = 5000):
    samples = []
    for _ in range(limit):
        sample = motion.step(DT)
        samples.append(sample)
        if sample.finished:
            return samples
    raise AssertionError("the motion did not finish")


def test_joint_move_arrives_inside_its_limits_in_the_planned_time():
    motion = JointMotion(6, V, A, J, LOWER, UPPER)
    target = np.array([1.0, -0.5, 0.3, 1.5, -1.2, 0.7])
    duration = motion.start(np.zeros(6), np.zeros(6), np.zeros(6), target)
    samples = _run(motion)
    np.testing.assert_allclose(samples[-1].position, target, atol=1e-9)
    assert len(samples) * DT == pytest.approx(duration, abs=DT)
    velocity = np.array([s.velocity for s in samples])
    acceleration = np.array([s.acceleration for s in samples])
    assert np.all(np.abs(velocity) <= V + 1e-9) and np.all(np.abs(acceleration) <= A + 1e-9)
    jerk = np.abs(np.diff(acceleration, axis=0)) / DT
    assert np.all(jerk <= J + 1e-6)
    # Synchronised: every joint finishes together, none earlier than the slowest.
    moving = np.abs(velocity) > 1e-9
    assert np.all(moving[-2][np.abs(target) > 0.1])


def test_velocity_cap_lowers_the_speed_of_one_move():
    motion = JointMotion(6, V, A, J, LOWER, UPPER)
    caps = np.array([0.5, 3.0, 3.0, 5.0, 5.0, 5.0])
    motion.start(np.zeros(6), np.zeros(6), np.zeros(6), np.full(6, 1.5), caps)
    velocity = np.array([s.velocity for s in _run(motion)])
    assert np.abs(velocity[:, 0]).max() == pytest.approx(0.5, abs=1e-6)


def test_a_move_started_at_speed_never_overshoots_a_limit():
    motion = JointMotion(1, [3.0], [4.5], [4.5], [-2.0], [2.0])
    # Moving at 3 rad/s toward the upper limit, 0.2 rad from it: braking would overshoot it.
    motion.start(np.array([1.8]), np.array([3.0]), np.array([0.0]), np.array([1.9]))
    positions = np.array([s.position[0] for s in _run(motion)])
    assert positions.max() <= 2.0 + 1e-9
    assert positions[-1] == pytest.approx(1.9)


def test_synchronised_moves_started_at_speed_never_leave_the_range():
    """200 random 6-joint moves started at speed near the range's edges, sampled at 2 ms: none leaves
    [lower, upper]. With Ruckig's own position_extrema deciding whether to re-plan from rest, 20 of them did (its
    extrema of synchronised profiles are wrong, pantor/ruckig#215)."""
    rng = np.random.default_rng(7)
    jerk = 10.0 * A
    for _ in range(200):
        motion = JointMotion(6, V, A, jerk, LOWER, UPPER)
        motion.start(rng.uniform(-1.9, 1.9, 6), rng.uniform(-0.8, 0.8, 6) * V, rng.uniform(-0.5, 0.5, 6) * A,
                     rng.uniform(-1.95, 1.95, 6))
        positions = []
        for _ in range(4000):
            sample = motion.step(0.002)
            positions.append(sample.position)
            if sample.finished:
                break
        positions = np.array(positions)
        assert positions.min() >= LOWER[0] - 1e-9 and positions.max() <= UPPER[0] + 1e-9


@pytest.mark.parametrize("interface", ["position", "velocity, synchronised", "velocity, each on its own"])
def test_position_range_is_the_range_the_trajectory_samples(interface):
    """The exact range from the constant-jerk segments holds every position sampled at 0.25 ms and comes within
    the sampling's resolution of the sampled extremes, for one Trajectory reused over 60 random 6-DoF plans (as
    the controller's moves and stops reuse theirs)."""
    rng = np.random.default_rng(3)
    otg, trajectory = Ruckig(6), Trajectory(6)
    for _ in range(60):
        inp = InputParameter(6)
        inp.current_position = rng.uniform(-2.0, 2.0, 6).tolist()
        inp.current_velocity = rng.uniform(-3.0, 3.0, 6).tolist()
        inp.current_acceleration = rng.uniform(-6.0, 6.0, 6).tolist()  # beyond A: Ruckig's brake segments
        if interface == "position":
            inp.target_position = rng.uniform(-2.0, 2.0, 6).tolist()
        else:
            inp.control_interface = ControlInterface.Velocity
            inp.target_velocity, inp.target_acceleration = [0.0] * 6, [0.0] * 6
            if interface.endswith("own"):
                inp.synchronization = Synchronization.No
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [3.0] * 6, [4.5] * 6, [45.0] * 6
        otg.calculate(inp, trajectory)
        times = np.arange(0.0, trajectory.duration, 2.5e-4).tolist() + [trajectory.duration]
        sampled = np.array([trajectory.at_time(t)[0] for t in times])
        low, high = position_range(trajectory)
        assert np.all(sampled >= low - 1e-9) and np.all(sampled <= high + 1e-9)
        np.testing.assert_allclose(low, sampled.min(axis=0), atol=1e-5)
        np.testing.assert_allclose(high, sampled.max(axis=0), atol=1e-5)


def _pose(rotation_vector, position):
    pose = np.eye(4)
    pose[:3, :3] = pin.exp3(np.asarray(rotation_vector, float))
    pose[:3, 3] = position
    return pose


def test_pose_smoother_arrives_and_respects_its_limits():
    smoother = PoseSmoother((0.5, 1.0, 5.0), (1.5, 3.0, 15.0))
    smoother.reset(_pose([0.1, 0.0, 0.0], [0.2, 0.1, 0.5]))
    target = _pose([0.4, -0.6, 1.2], [0.5, -0.1, 0.3])
    smoother.set_target(target)
    velocities = []
    for _ in range(2000):
        done = smoother.step(DT)
        velocities.append(smoother.velocity.copy())
        if done:
            break
    assert done
    np.testing.assert_allclose(smoother.pose(), target, atol=1e-9)
    velocities = np.array(velocities)
    assert np.abs(velocities[:, :3]).max() <= 0.5 + 1e-9 and np.abs(velocities[:, 3:]).max() <= 1.5 + 1e-9


def test_streamed_targets_keep_velocity_and_acceleration_continuous():
    smoother = PoseSmoother((0.5, 1.0, 5.0), (1.5, 3.0, 15.0))
    smoother.reset(_pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    positions, linear, angular = [], [], []
    for k in range(1200):
        if k % 7 == 0:  # about 30 Hz of new targets on a 200 Hz loop
            t = k * DT
            smoother.set_target(_pose([0.0, 0.0, 0.5 * np.sin(t)], [0.1 * np.cos(t), 0.1 * np.sin(t), 0.0]))
        smoother.step(DT)
        positions.append(smoother.pose()[:3, 3])
        v, w = smoother.twist()
        linear.append(v)
        angular.append(w)
    linear, angular = np.array(linear), np.array(angular)
    # Accelerations stay inside the limits across every re-targeting: no velocity jumps.
    assert np.abs(np.diff(linear, axis=0)).max() / DT <= 1.0 * 1.01
    assert np.linalg.norm(np.diff(angular, axis=0), axis=1).max() / DT <= 3.0 * np.sqrt(3) * 1.05
    assert np.abs(np.diff(np.array(positions), axis=0)).max() / DT <= 0.5 + 1e-6


def test_a_target_resent_at_the_resting_pose_is_already_reached():
    """A client re-sending the pose the smoother rests at (within 1e-13) gets no motion and no planning error."""
    smoother = PoseSmoother((0.5, 1.0, 5.0), (1.5, 3.0, 15.0))
    pose = np.eye(4)
    pose[:3, :3] = pin.exp3(np.array([0.3, -1.2, 0.5]))
    pose[:3, 3] = [0.1, 0.2, 0.3]
    smoother.reset(pose)
    rng = np.random.default_rng(0)
    for _ in range(200):
        again = pose.copy()
        again[:3, :3] = pose[:3, :3] @ pin.exp3(rng.normal(size=3) * 1e-13)
        again[:3, 3] += rng.normal(size=3) * 1e-13
        smoother.set_target(again)
        assert smoother.step(DT)
    assert np.allclose(smoother.pose(), pose, atol=1e-12)
    assert not np.any(smoother.velocity)


def test_a_late_tick_catches_up_on_the_plan_instead_of_stretching_it():
    """Stepping by the real elapsed periods (some ticks late) lands on the same samples as the plan's own time."""
    target = np.array([1.0, -0.5, 0.3, 1.5, -1.2, 0.7])
    steady, late = JointMotion(6, V, A, J, LOWER, UPPER), JointMotion(6, V, A, J, LOWER, UPPER)
    duration = steady.start(np.zeros(6), np.zeros(6), np.zeros(6), target)
    late.start(np.zeros(6), np.zeros(6), np.zeros(6), target)
    periods = np.tile([DT, DT, 4 * DT, DT], 500)  # every fourth tick 15 ms late
    elapsed = 0.0
    for period in periods:
        sample = late.step(period)
        elapsed += period
        steady_sample = steady.trajectory.at_time(min(elapsed, duration))
        np.testing.assert_allclose(sample.position, steady_sample[0], atol=1e-12)
        if sample.finished:
            break
    assert sample.finished and elapsed == pytest.approx(duration, abs=4 * DT)
    np.testing.assert_allclose(sample.position, target, atol=1e-12)
