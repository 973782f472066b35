"""Microseconds per call of the swerve base's pieces: inverse kinematics (plain and with the R1's steering limits,
steady and while a module flips), forward kinematics, the tip-over margin of a pose, and one chassis step.

Run: ``.venv/bin/python bench/swerve.py [--calls N]``. A baseline in the same run: the bare cost of building
the ChassisSpeeds argument, so that the kinematics' own share can be read off.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from r1_wbc.base.chassis import ChassisController
from r1_wbc.base.stability import TipOver
from r1_wbc.base.swerve import ChassisSpeeds, SteeringLimits, SwerveKinematics
from r1_wbc.control.state import ChassisFeedback
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import RobotModel


def per_call(function, calls: int) -> float:
    """Median over 5 batches of the mean time per call (µs)."""
    batches = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(calls):
            function()
        batches.append((time.perf_counter() - start) / calls * 1e6)
    return float(np.median(batches))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000, help="calls per batch (default 20000)")
    args = parser.parse_args()
    kinematics = SwerveKinematics()
    limits = SteeringLimits()
    angles = np.array([0.2, -0.3, 0.1])
    flipping = np.array([-0.66, 1.14, 1.57])  # (0, 1, 2.5): the front-left wanted at −66°, still at +90° – 0.5 rad
    speeds = np.array([0.5, 0.6, 0.4])
    robot = RobotModel()
    config = load_config(model=robot)
    q = robot.configuration({group: np.asarray(pose) for group, pose in config.ready_pose.items()})
    tip_over = TipOver(robot, config.chassis.wheel_radius, config.chassis.tip_over_safety_factor, config.payloads)
    chassis = ChassisController(config, robot)
    feedback = ChassisFeedback(np.zeros(3), np.zeros(3), 0.0)

    def chassis_step() -> None:
        chassis.command_twist(0.4, 0.2, 0.3, 0.0)
        chassis.step(feedback, 0.0, 0.005, configuration=q)

    figures = {
        "baseline: ChassisSpeeds(...) alone": per_call(lambda: ChassisSpeeds(0.4, 0.2, 0.3), args.calls),
        "inverse, no limits (to_module_states)": per_call(
            lambda: kinematics.to_module_states(ChassisSpeeds(0.4, 0.2, 0.3)), args.calls),
        "inverse with steering limits (module_commands)": per_call(
            lambda: kinematics.module_commands(ChassisSpeeds(0.4, 0.2, 0.3), angles, angles, limits, 0.005),
            args.calls),
        "  the same while a module flips": per_call(
            lambda: kinematics.module_commands(ChassisSpeeds(0.0, 1.0, 2.5), flipping, flipping, limits, 0.005),
            args.calls),
        "forward, least squares + residual": per_call(lambda: kinematics.to_chassis_speeds(angles, speeds),
                                                      args.calls),
        "tip-over margin (Pinocchio CoM + triangle)": per_call(lambda: tip_over.margin(q), args.calls),
        "ChassisController.step (driving, margin from q)": per_call(chassis_step, args.calls // 4),
    }
    for name, micros in figures.items():
        print(f"{name:50s} {micros:7.2f} µs/call")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
