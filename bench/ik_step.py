"""Time per control tick of the two-hand whole-body IK: r1_wbc (placo) against pink with DAQP, same model and task.

Run: ``.venv/bin/python bench/ik_step.py [--ticks N]``. Prints p50 and p99 per tick (µs) and the ratio.

Both solve the same QP each tick on the R1 (26 joints; the steering, wheel and finger joints held): two hand
frame tasks (position weight 1, orientation 0.5) tracking a moving target, a posture task, joint position and
velocity limits. The r1_wbc line "full tick" adds what our controller really does each tick: self-collision
constraints over the listed primitive pairs (the grippers as rows of balls: their geometry pairs are printed), the
velocity damper, the balance, torso-motion and continuity tasks, and the static-load rows (every torso and arm
joint's gravity load within its share, to first order). The
line "full tick, base in the IK" is the same with the base's planar motion in the QP (``set_base_free``): the left
hand's target in odom drifts forward at 0.3 m/s besides its circle, the base moves as the IK asks, and each tick
re-expresses the targets in base_link (``rebase``), as the controller does with its odometry.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from r1_wbc.control.ik import MASKED_GROUPS, WholeBodyIK
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import ARMS, GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, RobotModel, planar_pose


def moving_targets(start: dict[str, np.ndarray], k: int, dt: float) -> dict[str, np.ndarray]:
    """Hand targets on small circles (5 cm, 0.5 Hz) around their start poses."""
    t = k * dt
    targets = {}
    for i, arm in enumerate(ARMS):
        pose = start[arm].copy()
        pose[:3, 3] += 0.05 * np.array([np.cos(np.pi * t + i), np.sin(np.pi * t + i), 0.0]) - [0.05, 0.0, 0.0]
        targets[arm] = pose
    return targets


def percentiles(samples: list[float]) -> tuple[float, float]:
    values = np.array(samples) * 1e6
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def bench_placo(robot: RobotModel, config, ticks: int, full: bool, base: bool = False) -> tuple[list[float], int]:
    """Tick times (s) and the number of geometry pairs the IK checks."""
    same_as_pink = {"torso_motion_weight": 0.0, "balance_weight": 0.0, "continuity_weight": 0.0,
                    "self_collisions": False, "static_loads": False}
    cfg = config if full else config.model_copy(update={"ik": config.ik.model_copy(update=same_as_pink)})
    ik = WholeBodyIK(robot, cfg, 1.0 / config.control_rate_hz)
    ik.reset({g: np.array(v) for g, v in config.ready_pose.items()})
    start = {arm: ik.hand_pose(arm).copy() for arm in ARMS}
    base_pose = np.eye(4)  # base_link in odom, moved as the IK asks
    if base:
        ik.set_base_free(True)
    times = []
    for k in range(ticks):
        targets = moving_targets(start, k, ik.solver.dt)
        begin = time.perf_counter()
        if base:
            ik.rebase()
            targets["left_arm"][0, 3] += 0.3 * k * ik.solver.dt
            ik.set_hand_target("left_arm", np.linalg.inv(base_pose) @ targets["left_arm"], frame="odom")
            ik.set_hand_target("right_arm", targets["right_arm"])
        else:
            for arm, pose in targets.items():
                ik.set_hand_target(arm, pose)
        ik.step()
        times.append(time.perf_counter() - begin)
        if base:
            base_pose = base_pose @ planar_pose(*ik.base_displacement())
    return times, len(ik.robot.collision_model.collisionPairs) if cfg.ik.self_collisions else 0


def bench_pink(robot: RobotModel, config, ticks: int) -> list[float]:
    import pink
    from pink.limits import ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask, PostureTask

    model = robot.model.copy()
    held = [robot.joint_ids[j] for group in MASKED_GROUPS for j in GROUP_JOINTS[group]]
    # Hold the masked joints by reducing the model around the ready pose (pink has no per-joint mask).
    q_ready = robot.configuration(config.ready_pose)
    reduced = pin.buildReducedModel(model, held, q_ready)
    for group in MOTOR_GROUPS:
        limits = config.group(group)
        for i, joint in enumerate(GROUP_JOINTS[group]):
            jid = reduced.getJointId(joint)
            reduced.lowerPositionLimit[reduced.idx_qs[jid]] = limits.position_lower[i]
            reduced.upperPositionLimit[reduced.idx_qs[jid]] = limits.position_upper[i]
            reduced.velocityLimit[reduced.idx_vs[jid]] = limits.velocity[i]
    data = reduced.createData()
    q = np.zeros(reduced.nq)
    for group in MOTOR_GROUPS:
        for joint, value in zip(GROUP_JOINTS[group], config.ready_pose[group]):
            q[reduced.idx_qs[reduced.getJointId(joint)]] = value
    configuration = pink.Configuration(reduced, data, q)
    hands = {arm: FrameTask(GRIPPER_FRAMES[arm], position_cost=1.0, orientation_cost=0.5) for arm in ARMS}
    posture = PostureTask(cost=1e-4)
    posture.set_target(q)
    for arm, task in hands.items():
        task.set_target(configuration.get_transform_frame_to_world(GRIPPER_FRAMES[arm]))
    start = {arm: configuration.get_transform_frame_to_world(GRIPPER_FRAMES[arm]).homogeneous for arm in ARMS}
    limits = [ConfigurationLimit(reduced), VelocityLimit(reduced)]
    dt = 1.0 / config.control_rate_hz
    times = []
    for k in range(ticks):
        for arm, pose in moving_targets(start, k, dt).items():
            hands[arm].set_target(pin.SE3(pose))
        begin = time.perf_counter()
        velocity = pink.solve_ik(configuration, [*hands.values(), posture], dt, solver="daqp", limits=limits,
                                 damping=1e-3)
        configuration.integrate_inplace(velocity, dt)
        times.append(time.perf_counter() - begin)
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000, help="control ticks per solver (default 2000)")
    args = parser.parse_args()
    robot = RobotModel()
    config = load_config(model=robot)
    placo_same = percentiles(bench_placo(robot, config, args.ticks, full=False)[0])
    pink_same = percentiles(bench_pink(robot, config, args.ticks))
    full_times, pairs = bench_placo(robot, config, args.ticks, full=True)
    placo_full = percentiles(full_times)
    placo_base = percentiles(bench_placo(robot, config, args.ticks, full=True, base=True)[0])
    print(f"two-hand IK tick, {args.ticks} ticks each (µs)        p50      p99")
    print(f"  r1_wbc / placo, same task as pink          {placo_same[0]:8.1f} {placo_same[1]:8.1f}")
    print(f"  pink 4 / DAQP                              {pink_same[0]:8.1f} {pink_same[1]:8.1f}")
    print(f"  ratio pink / placo                         {pink_same[0] / placo_same[0]:8.2f} "
          f"{pink_same[1] / placo_same[1]:8.2f}")
    print(f"  r1_wbc full tick ({pairs} geometry pairs, damper, balance) {placo_full[0]:8.1f} {placo_full[1]:8.1f}")
    print(f"  r1_wbc full tick, base in the IK (odom target)         {placo_base[0]:8.1f} {placo_base[1]:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
