"""The simulated R1's swerve base: three steered wheel modules and the true pose of ``base_link`` on the floor.

Frames follow REP 103 (x forward, y left, z up). Module ``i`` steers about z at ``r_i = (x_i, y_i)`` in
``base_link``, the origin of ``steer_motor_joint{i}`` in the URDF. With steering angle ``θ_i`` and linear wheel
speed ``s_i`` it moves the floor under it at ``u_i = s_i·(cos θ_i, sin θ_i)`` (m/s, base frame).

The base moves by the rigid twist ``(v, ω)`` (v at the ``base_link`` origin) that best matches those module
velocities, ``min Σ_i |u_i − v − ω·ẑ × r_i|²``. About the modules' centroid ``c = mean(r_i)``, with
``ρ_i = r_i − c`` and ``ū = mean(u_i)``, the minimum is

    ω = Σ_i (ρ_i × (u_i − ū)) / Σ_i |ρ_i|²,      v = ū − ω·ẑ × c                     (rad/s, m/s)

(``a × b = a_x·b_y − a_y·b_x`` in the plane): the centroid moves at the mean module velocity. Each step the
modules steer toward their set points at most ``steering_rate·dt`` within ±``steering_limit`` and the wheel speeds
follow theirs with a first-order lag, ``s += (s_des − s)·(1 − e^(−dt/τ))``; the pose advances along the arc of
the step's twist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from r1_wbc.robot.model import GROUP_JOINTS, RobotModel
from r1_wbc.sim.config import ChassisPhysics
from r1_wbc.sim.driver_values import ModuleReadings, ModuleTargets

STRAIGHT = 1e-9  # rad: a step turning less than this is integrated as a straight line
SETTLED = 1e-9  # m/s: a wheel this close to its set speed has reached it


def module_positions(robot: RobotModel) -> np.ndarray:
    """The (x, y) of each steering axis in ``base_link`` (m, modules in driver order, 3 × 2), read from the URDF:
    the origins of the ``steer_motor_joint`` frames at the zero configuration."""
    q = robot.neutral()
    return np.array([robot.frame_pose(q, joint).translation[:2] for joint in GROUP_JOINTS["steering"]])


class RigidFit:
    """The rigid planar twist ``(v_x, v_y, ω)`` (m/s at the origin, rad/s) closest, in least squares, to the
    velocities of points at ``positions`` (n × 2, m; not all on one point). Since ``Σ ρ_i = 0``, the numerator
    of ω is ``Σ ρ_i × u_i``."""

    def __init__(self, positions: np.ndarray) -> None:
        positions = np.asarray(positions, dtype=float)
        self.centroid = positions.mean(axis=0)
        self.rho = positions - self.centroid
        self.spread = float(np.sum(self.rho * self.rho))
        if self.spread == 0.0:
            raise ValueError("the modules sit on one point: no rotation can be fitted")

    def twist(self, velocities: np.ndarray) -> np.ndarray:
        """The twist for module ``velocities`` (n × 2, m/s, base frame)."""
        mean = velocities.mean(axis=0)
        omega = float(self.rho[:, 0] @ velocities[:, 1] - self.rho[:, 1] @ velocities[:, 0]) / self.spread
        return np.array([mean[0] + omega * self.centroid[1], mean[1] - omega * self.centroid[0], omega])


@dataclass
class BasePose:
    """The true pose of ``base_link`` on the floor: x, y (m) and yaw (rad) in the world (odom) frame, and its twist
    ``(v_x, v_y, ω)`` in the base frame (m/s, rad/s)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    twist: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def advance(self, twist: np.ndarray, dt: float) -> None:
        """Move for ``dt`` (s) under the constant base-frame ``twist``: along the arc
        ``Δ_base = (v_x·sin φ − v_y·(1 − cos φ), v_x·(1 − cos φ) + v_y·sin φ) / ω`` with ``φ = ω·dt``
        (``v·dt`` when φ ≈ 0), rotated into the world by the yaw at the start."""
        vx, vy, omega = np.asarray(twist, dtype=float).tolist()
        turn = omega * dt
        if abs(turn) < STRAIGHT:
            dx, dy = vx * dt, vy * dt
        else:
            sin_t, one_minus_cos = math.sin(turn), 1.0 - math.cos(turn)
            dx = (vx * sin_t - vy * one_minus_cos) / omega
            dy = (vx * one_minus_cos + vy * sin_t) / omega
        cos_yaw, sin_yaw = math.cos(self.yaw), math.sin(self.yaw)
        self.x += cos_yaw * dx - sin_yaw * dy
        self.y += sin_yaw * dx + cos_yaw * dy
        self.yaw = math.remainder(self.yaw + turn, math.tau)
        self.twist = np.array([vx, vy, omega])


class SwerveBase:
    """The three modules' steering and wheels, and the base they carry. Advance with :meth:`step`."""

    def __init__(self, positions: np.ndarray, physics: ChassisPhysics) -> None:
        self.positions = np.asarray(positions, dtype=float)
        if self.positions.shape != (len(GROUP_JOINTS["steering"]), 2):
            raise ValueError(f"module positions must be {len(GROUP_JOINTS['steering'])} (x, y) pairs, "
                             f"got shape {self.positions.shape}")
        self.physics = physics
        self.fit = RigidFit(self.positions)
        self.steering = np.zeros(3)          # rad
        self.wheel_speed = np.zeros(3)       # m/s
        self.wheel_angle = np.zeros(3)       # rad, wheel rotation
        self.targets = ModuleTargets(np.zeros(3), np.zeros(3))
        self.pose = BasePose()
        self.resting = True  # set points reached and every wheel still: see step

    def set_targets(self, targets: ModuleTargets) -> None:
        """New module set points; steering angles beyond ±``steering_limit`` are held at the limit."""
        limit = self.physics.steering_limit
        self.targets = ModuleTargets(np.clip(np.asarray(targets.steering, float), -limit, limit),
                                     np.asarray(targets.wheel_speed, float).copy())
        self.resting = False

    def module_velocities(self) -> np.ndarray:
        """Each module's velocity over the floor (3 × 2, m/s, base frame)."""
        return self.wheel_speed[:, None] * np.column_stack([np.cos(self.steering), np.sin(self.steering)])

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds: steer, spin the wheels, move the base. A wheel speed within ``SETTLED`` of its
        set point takes it, so that a base told to stop comes to rest exactly (the lag alone only approaches it);
        at rest, with every set point reached and every wheel still, a step changes nothing and costs nothing."""
        if self.resting:
            return
        physics = self.physics
        most = physics.steering_rate * dt
        error = self.targets.steering - self.steering
        self.steering = np.where(np.abs(error) <= most, self.targets.steering, self.steering + np.sign(error) * most)
        lag = -math.expm1(-dt / physics.wheel_time_constant)  # 1 − e^(−dt/τ)
        speed = self.wheel_speed + (self.targets.wheel_speed - self.wheel_speed) * lag
        self.wheel_speed = np.where(np.abs(self.targets.wheel_speed - speed) < SETTLED, self.targets.wheel_speed, speed)
        self.wheel_angle += self.wheel_speed / physics.wheel_radius * dt
        self.pose.advance(self.fit.twist(self.module_velocities()), dt)
        self.resting = not self.wheel_speed.any() and bool(np.array_equal(self.steering, self.targets.steering))

    def readings(self, stamp: float) -> ModuleReadings:
        return ModuleReadings(self.steering.copy(), self.wheel_speed.copy(), stamp)
