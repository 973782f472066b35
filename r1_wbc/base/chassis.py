"""The swerve base: velocity commands to module set points, with timeouts, brake, remote control and odometry.

Path of a twist: validate (finite, not absurd) → clamp to the configured limits (1.5 m/s, 3 rad/s) → jerk-limited
velocity ramp (Ruckig, acceleration limits from config or ``/motion_target/chassis_acc_limit``) → swerve inverse
kinematics within the steering limits (:mod:`r1_wbc.base.swerve`) → ``control_chassis``.

- **Timeout**: no twist for ``chassis.command_timeout`` (0.5 s): the ramp goes to zero along the same profile,
  and the wheels keep their angles.
- **Brake**: while braking is requested and the base is at rest, the modules turn radially (each wheel pointing
  at the base's centre), a pattern in which no rigid motion can roll the wheels.
- **Safe stop** (a directive other than ``RUN`` from the safety supervisor): the ramp goes to zero at the configured
  maximum deceleration (a lower limit set on ``chassis_acc_limit`` no longer applies) and twists are refused with
  the directive's reason until it runs again; ``YIELD`` sends nothing.
- **Remote control**: while ``/controller`` reports mode 2 the remote drives the chassis and :meth:`step`
  returns no command; on return to mode 5 the base resumes from zero speed.

Odometry (:mod:`r1_wbc.base.odometry`) integrates the least-squares twist of the *measured* module states.
Each :meth:`ChassisController.step` advances the ramp by the real elapsed period (s).
"""

from __future__ import annotations

import math

import numpy as np

from r1_wbc.base.odometry import Odometry
from r1_wbc.base.swerve import ChassisSpeeds, SteeringLimits, SwerveKinematics, SwerveModuleState, fold
from r1_wbc.control.commands import CommandError
from r1_wbc.control.directives import RUN, Action, Directive
from r1_wbc.control.state import ChassisCommand, ChassisFeedback
from r1_wbc.control.trajectory import VelocityRamp
from r1_wbc.robot.config import ChassisConfig, R1Config

ABSURD_LINEAR = 10.0   # m/s: a twist beyond this is an error, not a request to clamp
ABSURD_ANGULAR = 20.0  # rad/s
AT_REST = 1e-3         # m/s or rad/s


class ChassisController:
    """Base velocity commands to swerve module set points; one :meth:`step` per control tick."""

    def __init__(self, config: R1Config) -> None:
        chassis = config.chassis
        self.config = chassis
        self.kinematics = SwerveKinematics()
        self.limits = SteeringLimits(angle=chassis.steering_limit, rate=chassis.steering_rate,
                                     max_wheel_speed=chassis.max_wheel_speed)
        self.max_acceleration = np.array([chassis.acceleration_x, chassis.acceleration_y, chassis.acceleration_yaw])
        self.ramp = VelocityRamp(3, self.max_acceleration,
                                 [chassis.jerk_linear, chassis.jerk_linear, chassis.jerk_angular])
        self.target = np.zeros(3)
        self.last_command: float | None = None
        self.angles: np.ndarray | None = None  # steering angles commanded last tick (rad)
        self.brake = False
        self.remote = False
        self.timed_out = True
        self.locked: str | None = None  # why twists are refused (a safe stop), or None
        self.odometry = Odometry()
        # The locking pattern: every wheel radial (pointing at the base origin), folded into the steering range.
        self.lock_angles = np.array([fold(SwerveModuleState(math.atan2(y, x), 1.0), 0.0, self.limits).angle
                                     for x, y in self.kinematics.positions])

    def command_twist(self, vx: float, vy: float, omega: float, now: float) -> str:
        """A base velocity request (m/s, m/s, rad/s in base_link) at time ``now`` (s); returns a warning when it was
        clamped to the configured limits ("" otherwise).

        Raises :class:`CommandError` for non-finite or absurd values (nothing changes). During a safe stop the
        supervised tick refuses twists before they get here."""
        request = np.array([vx, vy, omega], dtype=float)
        if not np.all(np.isfinite(request)):
            raise CommandError(f"base twist {request.tolist()} has non-finite values")
        if abs(vx) > ABSURD_LINEAR or abs(vy) > ABSURD_LINEAR or abs(omega) > ABSURD_ANGULAR:
            raise CommandError(f"base twist {request.tolist()} is absurd (beyond {ABSURD_LINEAR} m/s or "
                               f"{ABSURD_ANGULAR} rad/s)")
        linear, angular = self.config.max_linear_speed, self.config.max_angular_speed
        clamped = np.array([np.clip(vx, -linear, linear), np.clip(vy, -linear, linear),
                            np.clip(omega, -angular, angular)])
        self.target = clamped
        self.last_command = now
        self.timed_out = False
        if np.array_equal(clamped, request):
            return ""
        return f"base twist {request.tolist()} clamped to {clamped.tolist()} (limits {linear} m/s, {angular} rad/s)"

    def set_acceleration_limits(self, ax: float, ay: float, ayaw: float) -> None:
        """Acceleration limits of the ramp (m/s², m/s², rad/s²): finite and positive, at most the configured."""
        request = np.array([ax, ay, ayaw], dtype=float)
        if not (np.all(np.isfinite(request)) and np.all(request > 0.0)):
            raise CommandError(f"chassis acceleration limits {request.tolist()} must be finite and > 0")
        self.ramp.set_max_acceleration(np.minimum(request, self.max_acceleration))

    def retune(self, chassis: ChassisConfig) -> None:
        """Take new limits (``chassis`` differs from the running one in live keys only): the speed limits clamp the
        current target at once (the ramp brings the base down to it) and every later twist; the acceleration limits
        replace the ramp's (and any lower ones set on ``chassis_acc_limit``); the command timeout applies from the
        next tick."""
        self.config = chassis
        linear, angular = chassis.max_linear_speed, chassis.max_angular_speed
        self.target = np.clip(self.target, [-linear, -linear, -angular], [linear, linear, angular])
        self.max_acceleration = np.array([chassis.acceleration_x, chassis.acceleration_y, chassis.acceleration_yaw])
        self.ramp.set_max_acceleration(self.max_acceleration)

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
        """Integrate one chassis feedback sample into the odometry."""
        twist, residual = self.kinematics.to_chassis_speeds(measured.steering, measured.wheel_speed)
        self.odometry.integrate(twist, measured.stamp, residual)

    def _obey(self, directive: Directive) -> None:
        if directive.running:
            self.locked = None
        elif self.locked is None:  # safe stop: to zero at the configured maximum deceleration, twists refused
            self.locked = directive.reason or directive.action.value
            self.target = np.zeros(3)
            self.ramp.set_max_acceleration(self.max_acceleration)

    def step(self, measured: ChassisFeedback, now: float, period: float,
             directive: Directive = RUN) -> ChassisCommand | None:
        """Module set points for this tick, ``period`` s after the last one; None while the remote controller drives
        the chassis or the supervisor yields it to another node."""
        self._obey(directive)
        if self.remote or directive.action == Action.YIELD:
            self.angles = measured.steering.copy()
            return None
        if self.angles is None:
            self.angles = measured.steering.copy()
        if self.last_command is not None and now - self.last_command > self.config.command_timeout:
            self.target = np.zeros(3)
            self.timed_out = True
        self.ramp.set_target(self.target)
        velocity, _acceleration = self.ramp.step(period)
        at_rest = bool((np.abs(velocity) < AT_REST).all() and not self.target.any())
        if at_rest and self.brake:
            step = self.limits.rate * period
            self.angles = np.clip(self.lock_angles, self.angles - step, self.angles + step)
            return ChassisCommand(self.angles.copy(), np.zeros(self.kinematics.count))
        if at_rest and not velocity.any():  # at rest: the wheels keep their angles
            return ChassisCommand(self.angles.copy(), np.zeros(self.kinematics.count))
        states = self.kinematics.module_commands(ChassisSpeeds(*velocity), self.angles, measured.steering,
                                                 self.limits, period)
        self.angles = np.array([s.angle for s in states])
        return ChassisCommand(self.angles.copy(), np.array([s.speed for s in states]))

    @property
    def commanded_twist(self) -> np.ndarray:
        """The ramped twist of the last step (m/s, m/s, rad/s)."""
        return self.ramp.velocity.copy()

    @property
    def mode(self) -> str:
        """``remote`` (mode 2), ``braking`` (locked wheels at rest), ``stopped`` (no twist) or ``driving``."""
        if self.remote:
            return "remote"
        if self.brake and not np.any(self.commanded_twist):
            return "braking"
        if self.timed_out or self.locked is not None:
            return "stopped"
        return "driving"
