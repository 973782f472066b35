"""Microseconds per swerve kinematics call: inverse (plain and with the R1's steering limits) and forward.

Run: ``.venv/bin/python bench/swerve.py [--calls N]``. A baseline in the same run: the bare cost of building
the ChassisSpeeds argument, so that the kinematics' own share can be read off.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from r1_wbc.base.swerve import ChassisSpeeds, SteeringLimits, SwerveKinematics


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
    speeds = np.array([0.5, 0.6, 0.4])
    figures = {
        "baseline: ChassisSpeeds(...) alone": per_call(lambda: ChassisSpeeds(0.4, 0.2, 0.3), args.calls),
        "inverse, no limits (to_module_states)": per_call(
            lambda: kinematics.to_module_states(ChassisSpeeds(0.4, 0.2, 0.3)), args.calls),
        "inverse with steering limits (module_commands)": per_call(
            lambda: kinematics.module_commands(ChassisSpeeds(0.4, 0.2, 0.3), angles, angles, limits, 0.005),
            args.calls),
        "forward, least squares + residual": per_call(lambda: kinematics.to_chassis_speeds(angles, speeds),
                                                      args.calls),
    }
    for name, micros in figures.items():
        print(f"{name:50s} {micros:7.2f} µs/call")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
