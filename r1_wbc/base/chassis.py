"""The swerve base: velocity commands to module set points, with timeouts, brake, remote control and odometry.

Path of a twist: validate (finite, not absurd) → clamp to the configured limits (1.5 m/s, 3 rad/s) → jerk-limited
velocity ramp (Ruckig, acceleration limits from config or ``/motion_target/chassis_acc_limit``) → swerve inverse
kinematics within the steering limits (:mod:`r1_wbc.base.swerve`) → ``control_chassis``.

- **Timeout**: no twist for ``chassis.command_timeout`` (0.5 s): the ramp goes to zero along the same profile,
  and the wheels keep their angles.
- **Brake**: while braking is requested and the base is at rest, the modules turn radially (each wheel pointing
  at the base's centre), a pattern in which no rigid motion can roll the wheels.
- **Safe stop** (:meth:`stop`, from the safety supervisor): the ramp goes to zero at the configured maximum
  deceleration (a lower limit set on ``chassis_acc_limit`` no longer applies) and twists are refused with the
  reason until :meth:`release`.
- **Remote control**: while ``/controller`` reports mode 2 the remote drives the chassis and :meth:`step`
  returns no command; on return to mode 5 the base resumes from zero speed.

Odometry integrates the least-squares twist of the *measured* module states: ``(x, y, yaw)`` of ``base_link`` in
``odom`` (m, rad), with the twist in the base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from r1_wbc.control.commands import CommandError
from r1_wbc.robot.config import R1Config
from r1_wbc.control.state import ChassisCommand, ChassisFeedback
from r1_wbc.base.swerve import ChassisSpeeds, SteeringLimits, SwerveKinematics, SwerveModuleState, fold
from r1_wbc.control.trajectory import VelocityRamp

ABSURD_LINEAR = 10.0   # m/s: a twist beyond this is an error, not a request to clamp
ABSURD_ANGULAR = 20.0  # rad/s
AT_REST = 1e-3         # m/s or rad/s


@dataclass
class Odometry:
    """Pose of ``base_link`` in ``odom`` (m, rad) and its twist in the base frame, integrated from feedback."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    twist: ChassisSpeeds = field(default_factory=ChassisSpeeds)
    slip: float = 0.0        # m/s: residual of the least-squares twist
    stamp: float | None = None

    def integrate(self, twist: ChassisSpeeds, stamp: float) -> None:
        """Advance to ``stamp`` (s) under ``twist``, held since the previous stamp (midpoint heading)."""
        if self.stamp is not None and stamp > self.stamp:
            dt = min(stamp - self.stamp, 0.1)  # a long gap in feedback is not integrated as motion
            heading = self.yaw + 0.5 * twist.omega * dt
            self.x += (twist.vx * math.cos(heading) - twist.vy * math.sin(heading)) * dt
            self.y += (twist.vx * math.sin(heading) + twist.vy * math.cos(heading)) * dt
            self.yaw = math.remainder(self.yaw + twist.omega * dt, math.tau)
        self.twist = twist
        self.stamp = stamp


class ChassisController:
    """Base velocity commands to swerve module set points; one :meth:`step` per control tick of ``dt`` (s)."""

    def __init__(self, config: R1Config, dt: float) -> None:
        chassis = config.chassis
        self.config = chassis
        self.dt = dt
        self.kinematics = SwerveKinematics()
        self.limits = SteeringLimits(angle=chassis.steering_limit, rate=chassis.steering_rate,
                                     max_wheel_speed=chassis.max_wheel_speed)
        self.max_acceleration = np.array([chassis.acceleration_x, chassis.acceleration_y, chassis.acceleration_yaw])
        self.ramp = VelocityRamp(3, dt, self.max_acceleration,
                                 [chassis.jerk_linear, chassis.jerk_linear, chassis.jerk_angular])
        self.target = np.zeros(3)
        self.last_command: float | None = None
        self.angles: np.ndarray | None = None  # steering angles commanded last tick (rad)
        self.brake = False
        self.remote = False
        self.timed_out = True
        self.locked: str | None = None  # why twists are refused (a safe stop), or None
        self.odometry = Odometry()
        self.warnings: list[str] = []
        # The locking pattern: every wheel radial (pointing at the base origin), folded into the steering range.
        self.lock_angles = np.array([fold(SwerveModuleState(math.atan2(y, x), 1.0), 0.0, self.limits).angle
                                     for x, y in self.kinematics.positions])

    def command_twist(self, vx: float, vy: float, omega: float, now: float) -> None:
        """A base velocity request (m/s, m/s, rad/s in base_link) at time ``now`` (s).

        Raises :class:`CommandError` for non-finite or absurd values (nothing changes); clamps values beyond
        the configured limits, with a warning in :attr:`warnings`."""
        request = np.array([vx, vy, omega], dtype=float)
        if self.locked is not None:
            raise CommandError(f"base twist refused: {self.locked}")
        if not np.all(np.isfinite(request)):
            raise CommandError(f"base twist {request.tolist()} has non-finite values")
        if abs(vx) > ABSURD_LINEAR or abs(vy) > ABSURD_LINEAR or abs(omega) > ABSURD_ANGULAR:
            raise CommandError(f"base twist {request.tolist()} is absurd (beyond {ABSURD_LINEAR} m/s or "
                               f"{ABSURD_ANGULAR} rad/s)")
        linear, angular = self.config.max_linear_speed, self.config.max_angular_speed
        clamped = np.array([np.clip(vx, -linear, linear), np.clip(vy, -linear, linear),
                            np.clip(omega, -angular, angular)])
        if not np.array_equal(clamped, request):
            self.warnings.append(f"base twist {request.tolist()} clamped to {clamped.tolist()} "
                                 f"(limits {linear} m/s, {angular} rad/s)")
        self.target = clamped
        self.last_command = now
        self.timed_out = False

    def set_acceleration_limits(self, ax: float, ay: float, ayaw: float) -> None:
        """Acceleration limits of the ramp (m/s², m/s², rad/s²): finite and positive, at most the configured."""
        request = np.array([ax, ay, ayaw], dtype=float)
        if self.locked is not None:
            raise CommandError(f"chassis acceleration limits refused: {self.locked}")
        if not (np.all(np.isfinite(request)) and np.all(request > 0.0)):
            raise CommandError(f"chassis acceleration limits {request.tolist()} must be finite and > 0")
        self.ramp.set_max_acceleration(np.minimum(request, self.max_acceleration))

    def stop(self, reason: str) -> None:
        """Safe stop: ramp to zero at the configured maximum deceleration; refuse twists, saying ``reason``."""
        self.locked = reason
        self.target = np.zeros(3)
        self.ramp.set_max_acceleration(self.max_acceleration)

    def release(self) -> None:
        """End a safe stop: twists are accepted again (the base is at rest or still ramping to it)."""
        self.locked = None

    def set_brake(self, enabled: bool) -> None:
        self.brake = bool(enabled)

    def set_remote(self, active: bool) -> None:
        """Mode 2 (True): the remote drives the chassis. Leaving it resumes from zero speed."""
        if self.remote and not active:
            self.ramp.reset()
            self.target = np.zeros(3)
            self.last_command = None
            self.timed_out = True
        self.remote = bool(active)

    def update_odometry(self, measured: ChassisFeedback) -> None:
        twist, residual = self.kinematics.to_chassis_speeds(measured.steering, measured.wheel_speed)
        self.odometry.integrate(twist, measured.stamp)
        self.odometry.slip = residual

    def step(self, measured: ChassisFeedback, now: float) -> ChassisCommand | None:
        """Module set points for this tick, or None while the remote controller drives the chassis."""
        if self.remote:
            self.angles = measured.steering.copy()
            return None
        if self.angles is None:
            self.angles = measured.steering.copy()
        if self.last_command is not None and now - self.last_command > self.config.command_timeout:
            self.target = np.zeros(3)
            self.timed_out = True
        self.ramp.set_target(self.target)
        velocity, _acceleration = self.ramp.step()
        at_rest = bool(np.all(np.abs(velocity) < AT_REST) and np.all(self.target == 0.0))
        if self.brake and at_rest:
            step = self.limits.rate * self.dt
            self.angles = np.clip(self.lock_angles, self.angles - step, self.angles + step)
            return ChassisCommand(self.angles.copy(), np.zeros(self.kinematics.count))
        states = self.kinematics.module_commands(ChassisSpeeds(*velocity), self.angles, measured.steering,
                                                 self.limits, self.dt)
        self.angles = np.array([s.angle for s in states])
        return ChassisCommand(self.angles.copy(), np.array([s.speed for s in states]))

    @property
    def commanded_twist(self) -> np.ndarray:
        """The ramped twist of the last step (m/s, m/s, rad/s)."""
        return self.ramp.velocity

