"""The swerve base: velocity commands to module set points, with timeouts, brake, remote control and odometry.

Path of a twist: validate (finite, not absurd) → scale into the configured limits, the whole twist by one factor
so that the path keeps its curvature (norm of the linear velocity 1.5 m/s, 3 rad/s, no wheel above the maximum
wheel speed) → scale into the tip-over margin of the current pose (:mod:`r1_wbc.base.stability`) → one
jerk-limited velocity ramp for all three axes (:class:`~r1_wbc.control.trajectory.VelocityRamp`, synchronised in
phase: a change of twist, a stop included, moves along a straight line in twist space, so the base keeps its
direction and the wheels their angles) → swerve inverse kinematics within the steering limits
(:mod:`r1_wbc.base.swerve`) → ``control_chassis``.

- **Tip-over margin**: from the measured configuration of every tick (Pinocchio), the centre of mass's allowed
  acceleration ``a_max = g·d/(k·h)``. A held twist accelerates the centre of mass by at most
  ``c = |ω|·(|v| + |ω|·|r|)`` (:func:`~r1_wbc.base.stability.centripetal_acceleration`); the ramp heads for the
  requested twist scaled by ``s = √(CENTRIPETAL_SHARE·a_max / c)`` when ``c`` exceeds that share. The ramp's
  acceleration limits (configured, or lower from ``/motion_target/chassis_acc_limit``) are scaled by one factor so
  that the centre of mass's acceleration on the way, its change of speed together with the largest ``c``, stays
  within ``a_max`` (:meth:`ChassisController._ramp_acceleration`). :attr:`ChassisController.limited_by` says when
  the margin is what holds the base back.
- **Torque margin**: the motors bound the acceleration too (:class:`~r1_wbc.base.stability.TorqueLimits`): an
  accelerating base loads the upper body like a tilted gravity, and no torso or arm joint may be asked for more
  than ``chassis.torque_share`` of its torque limit by gravity and the base's acceleration together. The ramp and
  the held twists use the smaller of the two margins (the torque margin bounds the acceleration of ``base_link``,
  taken here as that of the centre of mass, which it equals while the base does not turn); :attr:`limited_by`
  names the one that holds the base back.
- **Timeout**: no twist for ``chassis.command_timeout`` (0.5 s): the ramp goes to zero along the same profile,
  and the wheels keep their angles (counted in :attr:`ChassisController.command_timeouts`, in the status).
- **Brake**: while braking is requested and the base is at rest, the modules turn radially (each wheel pointing
  at the base's centre), a pattern in which no rigid motion can roll the wheels.
- **Safe stop** (a directive other than ``RUN`` from the safety supervisor): the ramp goes to zero at the configured
  maximum deceleration (a lower limit set on ``chassis_acc_limit`` no longer applies; the tip-over margin does) and
  twists are refused with the directive's reason until it runs again; ``YIELD`` sends nothing.
- **Remote control**: while ``/controller`` reports mode 2 the remote drives the chassis. With
  ``remote.drive_chassis`` (the default) the sticks do, through this same path (:mod:`r1_wbc.base.remote`; their
  twists time out like any other) and host twists are refused; a change of mode ends the other source's twist and
  the ramp takes the base from its current speed to the new source's request. Without it, :meth:`step` returns no
  command in mode 2 (a driver that drives the chassis from the remote itself) and the base resumes from zero speed
  in mode 5.

:attr:`ChassisController.commanded_twist` is the twist the module set points deliver (their forward kinematics:
the ramp's twist once the modules point where they should, less while one turns); odometry
(:mod:`r1_wbc.base.odometry`) integrates the least-squares twist of the *measured* module states. Each
:meth:`ChassisController.step` advances the ramp by the real elapsed period (s).
"""

from __future__ import annotations

import math

import numpy as np

from r1_wbc.base.odometry import Odometry
from r1_wbc.base.stability import TipOver, TipOverMargin, TorqueLimits, TorqueMargin, centripetal_acceleration
from r1_wbc.base.swerve import ChassisSpeeds, SteeringLimits, SwerveKinematics, SwerveModuleState, fold
from r1_wbc.control.commands import CommandError
from r1_wbc.control.directives import RUN, Action, Directive
from r1_wbc.control.dynamics import RigidBodyDynamics
from r1_wbc.control.state import ChassisCommand, ChassisFeedback
from r1_wbc.control.trajectory import ON_LINE, VelocityRamp
from r1_wbc.robot.config import ChassisConfig, R1Config
from r1_wbc.robot.model import RobotModel

ABSURD_LINEAR = 10.0   # m/s: a twist beyond this is an error, not a request to clamp
ABSURD_ANGULAR = 20.0  # rad/s
AT_REST = 1e-3         # m/s or rad/s
CENTRIPETAL_SHARE = 0.75  # of the tip-over margin a held twist may use; the rest is for changing speed
MIN_RAMP_SCALE = 0.05     # the ramp keeps at least this share of its acceleration limits: the base can always stop
TIP_OVER = "tip-over margin"


class ChassisController:
    """Base velocity commands to swerve module set points; one :meth:`step` per control tick."""

    def __init__(self, config: R1Config, robot: RobotModel | None = None,
                 dynamics: RigidBodyDynamics | None = None) -> None:
        """``dynamics``: the rigid-body model whose payloads and torque limits the torque margin uses (the
        controller's, so that a payload change reaches it; none: one of the configured robot)."""
        chassis = config.chassis
        robot = robot if robot is not None else RobotModel()
        self.config = chassis
        self.kinematics = SwerveKinematics()
        self.limits = SteeringLimits(angle=chassis.steering_limit, rate=chassis.steering_rate,
                                     max_wheel_speed=chassis.max_wheel_speed,
                                     edge_tolerance=chassis.steering_edge_tolerance)
        self.max_acceleration = np.array([chassis.acceleration_x, chassis.acceleration_y, chassis.acceleration_yaw])
        self.acceleration_limits = self.max_acceleration.copy()  # the ramp's, before the tip-over margin
        self.ramp = VelocityRamp(3, self.max_acceleration,
                                 [chassis.jerk_linear, chassis.jerk_linear, chassis.jerk_angular])
        self.tip_over = TipOver(robot, chassis.wheel_radius, chassis.tip_over_safety_factor, config.payloads)
        self.torque_limits = TorqueLimits(dynamics if dynamics is not None else
                                          RigidBodyDynamics.from_config(robot, config), chassis.torque_share)
        # Until a measured configuration arrives, the margins of the ready pose.
        ready = robot.configuration({group: np.asarray(pose) for group, pose in config.ready_pose.items()})
        self.margin: TipOverMargin = self.tip_over.margin(ready)
        self.torque: TorqueMargin = self.torque_limits.margin(ready)
        self.target = np.zeros(3)   # the requested twist within the configured limits
        self.goal = np.zeros(3)     # the twist the ramp heads for: the target within the tip-over margin
        self.delivered = np.zeros(3)
        self.limited_by = ""
        self.last_command: float | None = None
        self.angles: np.ndarray | None = None  # steering angles commanded last tick (rad)
        self.steering_targets: np.ndarray | None = None  # where they were turning to (rad; None: at rest)
        self.brake = False
        self.remote = False  # /controller reports mode 2
        self.follows_sticks = config.remote.drive_chassis  # in mode 2: the sticks drive through us (else: no command)
        self.timed_out = True
        self.command_timeouts = 0  # how often a twist stream went silent for command_timeout (the ramp to zero)
        self.locked: str | None = None  # why twists are refused (a safe stop), or None
        self.odometry = Odometry()
        # The locking pattern: every wheel radial (pointing at the base origin), folded into the steering range.
        self.lock_angles = np.array([fold(SwerveModuleState(math.atan2(y, x), 1.0), 0.0, self.limits).angle
                                     for x, y in self.kinematics.positions])

    def command_twist(self, vx: float, vy: float, omega: float, now: float) -> str:
        """A base velocity request (m/s, m/s, rad/s in base_link) at time ``now`` (s); returns a warning when it was
        scaled into the configured limits ("" otherwise): the whole twist by one factor, so that its path keeps its
        curvature, until ``|(vx, vy)|`` ≤ ``max_linear_speed``, ``|ω|`` ≤ ``max_angular_speed`` and no wheel
        exceeds ``max_wheel_speed``.

        Raises :class:`CommandError` for non-finite or absurd values (nothing changes). During a safe stop the
        supervised tick refuses twists before they get here."""
        request = np.array([vx, vy, omega], dtype=float)
        if not np.all(np.isfinite(request)):
            raise CommandError(f"base twist {request.tolist()} has non-finite values")
        if abs(vx) > ABSURD_LINEAR or abs(vy) > ABSURD_LINEAR or abs(omega) > ABSURD_ANGULAR:
            raise CommandError(f"base twist {request.tolist()} is absurd (beyond {ABSURD_LINEAR} m/s or "
                               f"{ABSURD_ANGULAR} rad/s)")
        linear, angular, wheel = self.config.max_linear_speed, self.config.max_angular_speed, \
            self.config.max_wheel_speed
        speeds = np.hypot(*self.kinematics.module_velocities(ChassisSpeeds(vx, vy, omega)).T)
        scale = min(1.0, linear / max(math.hypot(vx, vy), 1e-12), angular / max(abs(omega), 1e-12),
                    wheel / max(float(speeds.max()), 1e-12))
        self.target = request * scale
        self.last_command = now
        self.timed_out = False
        if scale == 1.0:
            return ""
        return (f"base twist {request.tolist()} clamped to {np.round(self.target, 4).tolist()} (limits {linear} m/s "
                f"linear speed, {angular} rad/s, {wheel} m/s per wheel; the whole twist scaled, its path kept)")

    def set_acceleration_limits(self, ax: float, ay: float, ayaw: float) -> None:
        """Acceleration limits of the ramp (m/s², m/s², rad/s²): finite and positive, at most the configured."""
        request = np.array([ax, ay, ayaw], dtype=float)
        if not (np.all(np.isfinite(request)) and np.all(request > 0.0)):
            raise CommandError(f"chassis acceleration limits {request.tolist()} must be finite and > 0")
        self.acceleration_limits = np.minimum(request, self.max_acceleration)

    def retune(self, chassis: ChassisConfig) -> None:
        """Take new limits (``chassis`` differs from the running one in live keys only): the speed limits clamp the
        current target at once (the ramp brings the base down to it) and every later twist; the acceleration limits
        replace the ramp's (and any lower ones set on ``chassis_acc_limit``); the command timeout applies from the
        next tick."""
        self.config = chassis
        self.max_acceleration = np.array([chassis.acceleration_x, chassis.acceleration_y, chassis.acceleration_yaw])
        self.acceleration_limits = self.max_acceleration.copy()
        if self.last_command is not None and np.any(self.target):  # scaled as a whole into the new limits
            self.command_twist(*self.target, self.last_command)

    def set_brake(self, enabled: bool) -> None:
        self.brake = bool(enabled)

    def set_remote(self, active: bool) -> None:
        """Mode 2 (True): the remote drives the chassis; a change ends the twist of the source left behind. Without
        :attr:`follows_sticks` the chassis is not commanded in mode 2 and leaving it resumes from zero speed (the
        driver has moved the base meanwhile); with it the ramp goes on from where it is."""
        active = bool(active)
        if active != self.remote:
            self.target = np.zeros(3)
            self.last_command = None
            self.timed_out = True
            if not active and not self.follows_sticks:
                self.ramp.reset()
        self.remote = active

    @property
    def driven_by(self) -> str:
        """Who drives the base: ``host`` (mode 5), ``remote sticks`` (mode 2, through this path) or ``remote, not
        commanded`` (mode 2 without :attr:`follows_sticks`)."""
        if not self.remote:
            return "host"
        return "remote sticks" if self.follows_sticks else "remote, not commanded"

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
            self.acceleration_limits = self.max_acceleration.copy()

    @property
    def allowed_acceleration(self) -> float:
        """The acceleration (m/s²) the current pose stands: the smaller of the tip-over and the torque margin."""
        return min(self.margin.acceleration, self.torque.acceleration)

    @property
    def _margin_in_words(self) -> str:
        if self.torque.acceleration < self.margin.acceleration:
            return f"torque margin ({self.torque.joint}) {self.torque.acceleration:.2f} m/s²"
        return f"{TIP_OVER} {self.margin.acceleration:.2f} m/s²"

    def _within_margin(self, twist: np.ndarray) -> tuple[np.ndarray, bool]:
        """``twist`` scaled (as a whole) so that holding it uses at most :data:`CENTRIPETAL_SHARE` of the allowed
        acceleration, ``c(s·t) = s²·c(t)``; and whether it had to be."""
        allowed = CENTRIPETAL_SHARE * self.allowed_acceleration
        turning = centripetal_acceleration(twist, self.margin.lever)
        if turning <= allowed:
            return twist, False
        return twist * math.sqrt(allowed / turning), True

    def _ramp_acceleration(self, goal: np.ndarray) -> tuple[np.ndarray, bool]:
        """The ramp's acceleration limits towards ``goal`` within the tip-over margin, and whether the margin lowered
        them.

        From a state whose acceleration is along the change ``Δ`` = goal − current twist (at rest, cruising, or on
        such a ramp), the phase-synchronised ramp changes the twist at ``f'·Δ``, with ``f'`` at most
        ``min_i a_i/|Δ_i|`` under the limits ``a_i``: the centre of mass's velocity changes at
        ``a_t ≤ f'·(|Δv| + |Δω|·|r|)``; otherwise every axis follows its own profile, ``a_t ≤ |(a_x, a_y)| + a_ω·|r|``.
        On top comes a centripetal ``a_c``, at most the bound at the larger |v| and |ω| of the two ends. When the
        ramp is phase-synchronised and the current twist and the goal lie on one line through rest (a start, a stop,
        a change of speed along the path), the centre of mass's velocity keeps its direction, ``a_t`` is along it
        and ``a_c`` across it: ``|a|² = a_t² + a_c²``; otherwise ``|a| ≤ a_t + a_c``. All limits are scaled by one
        factor so that ``|a|`` stays within the margin, the reserve for ``a_t`` never below
        ``(1 − CENTRIPETAL_SHARE)·a_max`` (a base outside its margin slows along its path) and the factor never
        below :data:`MIN_RAMP_SCALE`."""
        limits = self.acceleration_limits
        velocity = self.ramp.velocity
        change = goal - velocity
        delta = np.abs(change)
        changing = delta > 1e-12
        if not changing.any():
            return limits, False
        lever, allowed = self.margin.lever, self.allowed_acceleration
        in_phase = self.ramp.on_line(goal)
        if in_phase:
            peak = float((limits[changing] / delta[changing]).min()) * (math.hypot(delta[0], delta[1])
                                                                         + delta[2] * lever)
        else:
            peak = math.hypot(limits[0], limits[1]) + limits[2] * lever
        omega = max(abs(goal[2]), abs(velocity[2]))
        linear = max(math.hypot(goal[0], goal[1]), math.hypot(velocity[0], velocity[1]))
        turning = omega * (linear + omega * lever)
        if in_phase and _through_rest(goal, velocity):
            reserve = math.sqrt(max(allowed**2 - turning**2, 0.0))
        else:
            reserve = allowed - turning
        reserve = max(reserve, (1.0 - CENTRIPETAL_SHARE) * allowed)
        if peak <= reserve:
            return limits, False
        return limits * max(reserve / peak, MIN_RAMP_SCALE), True

    def step(self, measured: ChassisFeedback, now: float, period: float, directive: Directive = RUN,
             configuration: np.ndarray | None = None, limit: tuple[float, str] = (1.0, "")) -> ChassisCommand | None:
        """Module set points for this tick, ``period`` s after the last one; None while the remote controller drives
        the chassis (without :attr:`follows_sticks`) or the supervisor yields it to another node. ``configuration``:
        the measured configuration
        (Pinocchio layout) whose tip-over margin applies from now on (None: the last one's); ``limit``: the share of
        the requested twist the ramp may head for (a hand held in the world that falls behind) and why."""
        self._obey(directive)
        if configuration is not None:
            self.margin = self.tip_over.margin(configuration)
            if self.target.any() or self.ramp.velocity.any():  # it bounds motion only (three RNEA calls a tick)
                self.torque = self.torque_limits.margin(configuration)
        if (self.remote and not self.follows_sticks) or directive.action == Action.YIELD:
            self.angles, self.steering_targets = measured.steering.copy(), None
            self.delivered = np.zeros(3)
            self.limited_by = ""
            return None
        if self.angles is None:
            self.angles = measured.steering.copy()
        if self.last_command is not None and now - self.last_command > self.config.command_timeout:
            self.target = np.zeros(3)
            if not self.timed_out:  # counted once per silence
                self.command_timeouts += 1
            self.timed_out = True
        share, reason = limit
        self.goal, turning = self._within_margin(self.target * share)
        limits, slowed = self._ramp_acceleration(self.goal)
        self.ramp.set_target(self.goal)
        self.ramp.set_max_acceleration(limits)
        velocity, _acceleration = self.ramp.step(period)
        held_back = share < 1.0 and self.target.any()
        self.limited_by = self._margin_in_words if turning or slowed else (reason if held_back else "")
        at_rest = bool((np.abs(velocity) < AT_REST).all() and not self.goal.any())
        if at_rest and (self.brake or not velocity.any()):
            self.delivered, self.steering_targets = np.zeros(3), None
            if self.brake:  # the locking pattern, turned to at the steering rate
                step = self.limits.rate * period
                self.angles = np.clip(self.lock_angles, self.angles - step, self.angles + step)
            return ChassisCommand(self.angles.copy(), np.zeros(self.kinematics.count))
        modules = self.kinematics.module_commands(ChassisSpeeds(*velocity), self.angles, measured.steering,
                                                  self.limits, period, self.steering_targets)
        self.angles, self.steering_targets = modules.angles, modules.targets
        self.delivered = self.kinematics.to_chassis_speeds(modules.angles, modules.speeds)[0].as_array()
        return ChassisCommand(self.angles.copy(), modules.speeds)

    @property
    def base_acceleration(self) -> np.ndarray:
        """The acceleration (m/s², base_link: x, y, z = 0) of the ``base_link`` origin along the ramp's motion,
        ``a = v̇ + ω × v`` from the ramp's twist ``(v_x, v_y, ω)`` and its rate."""
        vx, vy, omega = self.ramp.velocity
        ax, ay, _alpha = self.ramp.acceleration
        return np.array([ax - omega * vy, ay + omega * vx, 0.0])

    @property
    def commanded_twist(self) -> np.ndarray:
        """The twist the last step's module set points deliver (m/s, m/s, rad/s): their forward kinematics."""
        return self.delivered.copy()

    @property
    def ramped_twist(self) -> np.ndarray:
        """The ramp's twist of the last step (m/s, m/s, rad/s), before the swerve kinematics."""
        return self.ramp.velocity.copy()

    @property
    def mode(self) -> str:
        """``remote`` (mode 2, not commanded), ``braking`` (locked wheels at rest), ``stopped`` (no twist) or
        ``driving`` (the sticks' twists included)."""
        if self.remote and not self.follows_sticks:
            return "remote"
        if self.brake and not np.any(self.ramp.velocity):
            return "braking"
        if self.timed_out or self.locked is not None:
            return "stopped"
        return "driving"


def _through_rest(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the twists ``a`` and ``b`` lie on one line through rest (either of them zero included)."""
    return float(np.linalg.norm(np.cross(a, b))) <= ON_LINE * float(np.linalg.norm(a) * np.linalg.norm(b))
