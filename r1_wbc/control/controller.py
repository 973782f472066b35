"""WholeBodyController: the modes and the per-tick step from measured state to motor commands.

Every motor group (torso, left arm, right arm) has a commanded state ``(q_c, v_c, a_c)`` and a mode:

- **hold**: ``q_c`` fixed (the pose measured on entering hold, or where the last motion ended);
- **free-drive** (arms): ``q_c`` = the measured pose, ``kp`` = 0, light damping, so the arm floats under a hand;
- **joint move**: ``q_c`` follows a synchronised, jerk-limited Ruckig trajectory to a joint target; a planned move
  (:class:`~r1_wbc.control.commands.PlannedMove`, the planner's goal configuration for hand targets) is one such
  move of several groups that finish together, after which they hold with the hand targets recorded;
- **ik**: ``q_c`` follows the whole-body IK, which tracks the jerk-limited smoothing of each hand target; the IK's
  joint limits for each step are narrowed to the braking distance, so that it slows down before them. (Its steps
  are not themselves jerk-limited: near the wrist singularity they can turn sharply.) A hand target brings every
  group that is not in free-drive or a joint move under the IK, so the torso joins in and the other hand keeps its
  pose; once every hand has settled, those groups return to hold where they are. A target in ``odom`` stays where it is
  in the world while the base moves (the step's ``base_pose`` and ``base_velocity`` express it in base_link at each IK
  step's time), and the IK keeps tracking it; while hand targets in odom keep arriving (within
  ``chassis.command_timeout``) and the caller lets the base follow them, the base is part of the IK's QP and
  :class:`ControlOutput` carries the twist it asks for. A hand held in the world
  (:class:`~r1_wbc.control.commands.HoldInWorld`) has its current pose in odom as its target; the output's
  ``base_limit`` then slows the base as the hand falls behind that pose.
- **velocity** (torso): ``q_c`` integrates the joint velocities that realise a twist of ``torso_link4``,
  ``q̇ = Jᵀ(J·Jᵀ + λ²I)⁻¹·t`` with ``J`` the rows (vx, vz, ωy, ωz) of its Jacobian, each joint's speed bounded by
  its limit and by the braking speed at a distance ``d`` from its position limit, through a jerk-limited ramp; a
  twist stream silent for ``safety.stream_timeout`` ramps to rest, and the torso holds.

Motor commands: ``p_des = q_c``, ``v_des = v_c``, configured gains (free-drive: ``kp`` = 0) times the group's gain
scale, and ``t_ff = M(q)·a_c + C(q, v_c)·v_c + g(q)`` at the measured ``q`` (just g(q) at rest), clamped to the
torque limits with every clamp reported. Transitions start from the current commanded state, so ``p_des``,
``v_des`` and ``t_ff`` stay continuous; hold entered from free-drive captures the measured pose, which free-drive
was sending. Every way a motion ends other than at its goal (a pause, a stop, an infeasible or failed IK step) is
the time-optimal jerk-limited stop from the commanded state (:class:`~r1_wbc.control.tracking.JointStop`): the
velocity changes by at most ``a_max·period`` per tick and the acceleration by at most ``j_max·period``.

One direction of control: user commands arrive through :meth:`apply`, the safety supervisor's verdict through the
``directives`` of :meth:`step` (:mod:`r1_wbc.control.directives`), which the controller obeys: a paused group comes
to rest along its stop and resumes re-planned from where it is; a stopped one ends its motion the same way, and moves
``p_des`` to the measured pose when released, as does one paused in the damped hold of lost feedback when the
feedback returns (seconds without it, a driver restart: the group may have sagged, and nothing pulls it back); a
yielded one sends nothing and holds the measured pose when it comes back; a damped one ramps its kp down; a brake
ends the motion along its jerk-limited stop. Results are values:
:class:`ControlOutput` carries the commands and the events of the tick.

``period`` is the real time since the previous tick (s): plans advance by it, so a late tick catches up; it is capped
at :data:`MAX_PERIOD` so that after a stall of the process no command jumps further than ``v_max·MAX_PERIOD``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import pinocchio as pin

from r1_wbc.control.commands import (CommandError, FreeDrive, HoldInWorld, JointTarget, PayloadChange, PlannedMove,
                                     PoseRequest, PoseTarget, StrokeTarget, TorsoTwist, resolve)
from r1_wbc.control.directives import RUN, Action, Directive
from r1_wbc.control.dynamics import Payload, RigidBodyDynamics
from r1_wbc.control.events import Event, Level
from r1_wbc.control.ik import IKStatus, WholeBodyIK
from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.control.state import MotorCommand, RobotState
from r1_wbc.control.step_limits import braking_acceleration
from r1_wbc.control.tilt import GravityDirection
from r1_wbc.control.tracking import JointStop, braking_distance, braking_speed, stopping_point
from r1_wbc.control.trajectory import JointMotion, PoseSmoother, TrajectoryError, VelocityRamp, straight_limits
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import (ARMS, BASE_FRAME, GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, ODOM_FRAME, TORSO_FRAME,
                                RobotModel, planar_pose)

# IK groups return to hold once every smoothed target has arrived and each hand has stayed this close to its
# target for SETTLED_TIME (what remains is slow posture drift in the null space, not worth the motion).
SETTLED_POSITION = 5e-4   # m
SETTLED_ORIENTATION = 2e-3  # rad
SETTLED_TIME = 0.25       # s
# A joint target's goal may load a joint statically up to this share of its torque limit (the rest is for moving
# there and for disturbances); beyond it the target is refused.
GOAL_TORQUE_SHARE = 0.9
# A joint target's path that comes nearer than this between collision primitives (negative: that far into each
# other; they are drawn around the links with room to spare) is reported as a warning. Straight joint paths back to
# ready from poses the IK reached dip 10–33 mm into them, so refusing would leave the arm with no way back.
JOINT_MOVE_CLEARANCE = -0.03  # m
# A planned move's joint path may bring no listed pair nearer than this: its goal is clear by ik.collision_margin, and
# a path into contact is refused (the planner routes around contact with vias: r1_wbc/planning/route.py).
PLANNED_PATH_CLEARANCE = 0.0  # m
# ... and no pose on the way may load a joint statically beyond this share of its torque limit (the planner's routes
# keep within 80 %, or within the goal's share where more: 90 % for the arms, and 1 % over at a bulge)
PLANNED_PATH_LOAD = 0.92
# A joint or planned move is slowed down (velocity, acceleration and jerk limits by k, k², k³) until its inverse
# dynamics ask at most this share of each torque limit: at the configured limits a planned move to a low two-handed
# goal asked the torso for its full 100 Nm, lagged behind and rang on for 3 s after arriving (hands 76 mm off then)
MOVE_TORQUE_SHARE = 0.95
MOVE_SLOWDOWN_TRIES = 4
MAX_MOVE_SLOWDOWN = 4.0
MOVE_TORQUE_SAMPLES = 60  # states of a move checked (at most every 10 ms)
MAX_PERIOD = 0.025        # s: the most a single tick advances the plans (a longer stall makes the motion late)
GAIN_RAMP_STEP = 0.1      # s: the most one tick advances a gain ramp
OVERLOAD_BAND = 0.05        # share of the static torque share an IK step may take a joint beyond it
MAX_IK_STEPS = 5          # IK steps of the nominal period in one late tick
TORSO_TWIST_ROWS = (0, 2, 4, 5)  # of a frame Jacobian: vx, vz, ωy, ωz, the directions the torso moves its top in
TORSO_DAMPING = 0.05      # λ of the torso's damped least squares (m or rad)
AT_REST = 1e-6            # rad/s
VIA_AT = 1e-6             # rad: a group this near a via is where the next leg of its planned move was planned from
SPEED_RESERVE = 0.999     # share of the speed limit a jerk-limited continuation of the IK's state may reach
IDLE_STATUS_PERIOD = 1.0  # s between IK status updates while no hand has a target
TORSO_DYNAMIC_SHARE = 0.5       # of the torque a torso joint's static load leaves, for the torso's own acceleration
TORSO_ACCELERATION_FLOOR = 0.2  # share of the configured torso acceleration that is always allowed (it must stop)
# A hand held in the world this far behind its pose slows the base (full speed below the first, none beyond the second)
HOLD_SLOW = (2e-3, np.radians(0.3))   # m, rad
HOLD_STOP = (6e-3, np.radians(1.0))   # m, rad
BASE_CREEP = (5e-3, 1e-2)  # m/s, rad/s: a base twist the IK asks below both of these is none
GRIPPERS: tuple[str, ...] = ("left_gripper", "right_gripper")


class Mode(str, Enum):
    HOLD = "hold"
    FREE_DRIVE = "free_drive"
    JOINT_MOVE = "joint_move"
    IK = "ik"
    VELOCITY = "velocity"  # the torso, following a twist of torso_link4 (``target_speed_torso``)


@dataclass
class _HandOver:
    """The hand targets a planned move of ``groups`` was made for, the hands' targets once every one of the groups
    has ``arrived`` at its goal; ``following``: targets sent for its arms meanwhile, for the IK from there."""

    groups: frozenset[str]
    targets: tuple[PoseTarget, ...]
    arrived: set[str] = field(default_factory=set)
    following: dict[str, PoseTarget] = field(default_factory=dict)
    legs: list[dict[str, np.ndarray]] = field(default_factory=list)  # the goals after the one moved to now
    slowdowns: list[float] = field(default_factory=list)  # each leg's, as its probe was planned and checked
    via: dict[str, np.ndarray] = field(default_factory=dict)  # the goals moved to now (where the next leg starts)


@dataclass(frozen=True)
class MoveTiming:
    """A synchronised move as planned: its ``duration`` (s), the ``slowdown`` it was planned with, and
    ``overload``: the torque ratio (:meth:`WholeBodyController._move_torque_ratio`) it still asks after the
    slowdown search ended at its cap, 0 where within (or not searched)."""

    duration: float
    slowdown: float
    overload: float = 0.0


@dataclass(frozen=True)
class ControlOutput:
    """One tick's result: motor commands per group in driver order (None: yielded, send nothing), gripper strokes
    (mm), the feedforward clamps (joint → (asked, sent) Nm), the tick's events, the twist the IK asks of the base
    while it follows hand targets, and the share of the base's twist a hand held in the world allows."""

    commands: dict[str, MotorCommand | None]
    strokes_mm: dict[str, float]
    clamped: dict[str, tuple[float, float]] = field(default_factory=dict)
    events: tuple[Event, ...] = ()
    base_twist: np.ndarray | None = None   # (vx, vy, ω) in base_link the hand targets ask of the base (None: none)
    base_limit: tuple[float, str] = (1.0, "")  # share of its twist the base may take (1: all), and why less


class WholeBodyController:
    """Modes and motor commands for torso and arms, and gripper strokes: :meth:`apply` user commands, then one
    :meth:`step` per control tick."""

    def __init__(self, robot: RobotModel, config: R1Config) -> None:
        self.robot = robot
        self.config = config
        self.nominal_period = 1.0 / config.control_rate_hz
        self.dynamics = RigidBodyDynamics.from_config(robot, config)
        self.ik = WholeBodyIK(robot, config, self.nominal_period)
        cartesian = config.cartesian
        self.smoothers = {arm: PoseSmoother((cartesian.linear_velocity, cartesian.linear_acceleration,
                                             cartesian.linear_jerk),
                                            (cartesian.angular_velocity, cartesian.angular_acceleration,
                                             cartesian.angular_jerk)) for arm in ARMS}
        self.hand_targets: dict[str, PoseTarget | None] = {arm: None for arm in ARMS}
        self.notes = {g: "" for g in MOTOR_GROUPS}  # how each group's latest command was read, where not plain
        torso = config.group("torso")
        self.torso_ramp = VelocityRamp(robot.group_size("torso"), torso.array("acceleration"), torso.array("jerk"))
        self.torso_twist = np.zeros(4)
        self.torso_twist_at = -np.inf
        self.smoother_frames = {arm: BASE_FRAME for arm in ARMS}  # the frame each hand's smoothing runs in
        def joint_motion(g: str) -> JointMotion:
            section = config.group(g)
            return JointMotion(robot.group_size(g), section.array("velocity"), section.array("acceleration"),
                               section.array("jerk"), section.array("position_lower"), section.array("position_upper"))

        self.motions = {g: joint_motion(g) for g in MOTOR_GROUPS}
        # The same moves planned again to check them before they start (so a refused one leaves the running one).
        self._probes = {g: joint_motion(g) for g in MOTOR_GROUPS}
        self.hard_lower = {g: robot.limits(g).lower for g in MOTOR_GROUPS}  # the URDF's position range (rad)
        self.hard_upper = {g: robot.limits(g).upper for g in MOTOR_GROUPS}
        self._motor_v_index = np.concatenate([robot.v_index[g] for g in MOTOR_GROUPS])
        self._motor_torque_limits = np.concatenate([config.group(g).array("torque") for g in MOTOR_GROUPS])
        self._motor_joints = [joint for g in MOTOR_GROUPS for joint in GROUP_JOINTS[g]]
        self.self_collisions = (SelfCollisions(robot, self.ik.collision_pairs) if config.ik.self_collisions
                                else None)
        self.modes: dict[str, Mode] = {group: Mode.HOLD for group in MOTOR_GROUPS}
        self.q_c = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self.v_c = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self.a_c = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self.stops = {g: JointStop(robot.group_size(g), config.group(g).array("acceleration"),
                                   config.group(g).array("jerk"), config.group(g).array("position_lower"),
                                   config.group(g).array("position_upper")) for g in MOTOR_GROUPS}
        self.kp = {g: config.group(g).array("kp") for g in MOTOR_GROUPS}
        self.kd = {g: config.group(g).array("kd") for g in MOTOR_GROUPS}
        self.accel_limit = {g: config.group(g).array("acceleration") for g in MOTOR_GROUPS}
        self.velocity_limit = {g: config.group(g).array("velocity") for g in MOTOR_GROUPS}
        self.jerk_limit = {g: config.group(g).array("jerk") for g in MOTOR_GROUPS}
        self.free_drive_kd = {arm: config.group(arm).array("free_drive_kd") if config.group(arm).free_drive_kd
                              else np.zeros(robot.group_size(arm)) for arm in ARMS}
        self.gain_scale = {g: 1.0 for g in MOTOR_GROUPS}
        # Configured gains on their way to new values (:meth:`retune`): group → (from, to, time elapsed), each gain
        # vector kp, kd (and an arm's free-drive kd) end to end.
        self._gain_ramps: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
        self.static_share = {g: config.ik.static_torque_share(g) for g in MOTOR_GROUPS}
        self.torque_limited: list[str] = []
        self.stroke_mm: dict[str, float] = {}
        self.stroke_target_mm: dict[str, float] = {}
        # What the supervisor's directives have done to each group (the controller's own bookkeeping).
        self.frozen: set[str] = set()        # paused: standing still, motion kept
        self.paused_with: set[str] = set()   # of the frozen, those paused only because another IK group was
        self.stopped: set[str] = set()       # stopped by a latched reason: motion ended, re-hold on release
        self.lost: set[str] = set()          # paused in the damped hold of lost feedback: re-hold when it returns
        self.actions: dict[str, Action] = {g: Action.RUN for g in (*MOTOR_GROUPS, *GRIPPERS)}
        self.started = False
        self._zeros = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self._v_full = np.zeros(robot.nv)
        self._a_full = np.zeros(robot.nv)
        self._base_acceleration: np.ndarray | None = None  # m/s², base_link: what the base is commanded to do
        self.gravity_direction = GravityDirection(config.tilt, config.safety.feedback_lost_timeout,
                                                  float(np.linalg.norm(self.dynamics.model.gravity.linear)))
        self._q_plan = robot.neutral()
        self._settled_time = 0.0
        # The IK's own state (it steps by the nominal period; the commands extrapolate it by the time owed).
        self._q_ik = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self._v_ik = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self._a_ik = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self._ik_owed = 0.0
        self._q_sent = {g: np.zeros(robot.group_size(g)) for g in MOTOR_GROUPS}
        self._reported_modes: dict[str, Mode] = dict(self.modes)
        self.clamped_joints: set[str] = set()
        self._ik_status: tuple[float, IKStatus] | None = None  # (when, what)
        self._events: list[Event] = []  # raised outside step (apply, the directives), reported by the next step
        self._hand_over: _HandOver | None = None  # of the planned move under way
        self._ik_after_stop: set[str] = set()  # arms whose hand target the IK takes once their braked move is at rest
        self.base_pose = np.eye(4)      # base_link in odom at this tick (4×4), from the caller's odometry
        self._ik_world = np.eye(4)      # base_link in odom at the IK's last step (where its world stood)
        self._base_velocity = np.zeros(3)  # the base's measured twist at this tick (vx, vy m/s, ω rad/s, base_link)
        self.held_in_world: set[str] = set()  # arms whose hand keeps its pose in odom (HoldInWorld)
        self._odom_target_at = {arm: -np.inf for arm in ARMS}  # when each arm's latest target in odom came (s)
        self.base_twist: np.ndarray | None = None  # what the IK asks of the base this tick (None: nothing)
        self._asked_of_base = np.zeros(3)

    # --- start and user commands ------------------------------------------------------------------------

    def start(self, state: RobotState) -> None:
        """Enter hold for torso and arms at the measured pose (the first command must not move the robot); their
        feedback must be in ``state``. A gripper starts at its measured stroke when its own feedback arrives."""
        for group in MOTOR_GROUPS:
            self.hold_measured(group, state)
        self._start_grippers(state)
        self.started = True

    def _start_grippers(self, state: RobotState) -> None:
        for gripper, stroke in state.stroke_mm.items():
            if gripper not in self.stroke_mm:
                self.stroke_mm[gripper] = self.stroke_target_mm[gripper] = stroke

    def apply(self, command: PoseRequest | JointTarget | TorsoTwist | StrokeTarget | FreeDrive | HoldInWorld
              | PayloadChange, state: RobotState, directives: Mapping[str, Directive], now: float,
              base_pose: np.ndarray | None = None) -> str:
        """Apply a user command at ``now`` (s; ``state`` assembled, ``directives`` of this tick, ``base_pose`` the
        base's pose in odom, 4×4: none, where it was last); returns a sentence for the log. Raises
        :class:`CommandError` (nothing changes) when the command is refused."""
        if not self.started:
            raise CommandError("not commanding yet: waiting for driver feedback")
        if base_pose is not None:
            self.base_pose = base_pose
        if isinstance(command, PoseRequest):
            message = self._set_hand_target(resolve(self.robot, state.q, command), directives)
            if command.frame == ODOM_FRAME:
                self._odom_target_at[command.arm] = now
            return message
        if isinstance(command, HoldInWorld):
            return self._set_hold_in_world(command, directives)
        if isinstance(command, JointTarget):
            return self._set_joint_target(command, directives)
        if isinstance(command, PlannedMove):
            return self._set_planned_move(command, directives)
        if isinstance(command, TorsoTwist):
            return self._set_torso_twist(command, directives, now)
        if isinstance(command, StrokeTarget):
            return self._set_stroke_target(command, directives)
        if isinstance(command, FreeDrive):
            return self._set_free_drive(command, state, directives)
        if isinstance(command, PayloadChange):
            try:
                payload = Payload(command.mass, command.com)
            except ValueError as exc:
                raise CommandError(f"{command.arm} payload: {exc}") from None
            if command.arm not in ARMS:
                raise CommandError(f"unknown arm {command.arm!r}; arms: {', '.join(ARMS)}")
            self.dynamics.set_payload(command.arm, payload)
            return f"{command.arm} payload: {payload.mass:g} kg at {list(payload.com)} m"
        raise CommandError(f"the controller does not take {type(command).__name__} commands")

    @staticmethod
    def _check_accepted(group: str, what: str, directives: Mapping[str, Directive]) -> None:
        refusal = directives.get(group, RUN).refuse
        if refusal:
            raise CommandError(f"{what} refused: {refusal}")

    def _set_free_drive(self, command: FreeDrive, state: RobotState, directives: Mapping[str, Directive]) -> str:
        arm = command.arm
        if arm not in ARMS:
            raise CommandError(f"unknown arm {arm!r}; arms: {', '.join(ARMS)}")
        self._check_accepted(arm, f"{arm} free-drive", directives)
        self._drop_hand_over(arm)
        previous = self.modes[arm]
        self.hand_targets[arm] = None
        self.frozen.discard(arm)
        if command.enabled:
            self.modes[arm] = Mode.FREE_DRIVE
            self.stops[arm].active = False
        elif previous == Mode.FREE_DRIVE:  # p_des was the measured pose: no further outside the range than it was
            self.hold_measured(arm, state, sent=self.q_c[arm])
        else:  # in motion (or holding): p_des is the commanded path, which the measured pose lags; stop along it
            self._safe_hold(arm)
        return f"{arm}: {previous.value} -> {self.modes[arm].value}"

    def _set_stroke_target(self, command: StrokeTarget, directives: Mapping[str, Directive]) -> str:
        gripper = command.gripper
        if gripper not in GRIPPERS:
            raise CommandError(f"unknown gripper {gripper!r}; grippers: {', '.join(GRIPPERS)}")
        if gripper not in self.stroke_target_mm:
            raise CommandError(f"{gripper} stroke refused: no feedback from the gripper yet")
        self._check_accepted(gripper, f"{gripper} stroke", directives)
        if not np.isfinite(command.stroke_mm):
            raise CommandError(f"{gripper} stroke {command.stroke_mm} mm is not finite")
        limits = self.config.gripper
        self.stroke_target_mm[gripper] = float(np.clip(command.stroke_mm, limits.stroke_min_mm, limits.stroke_max_mm))
        return f"{gripper}: stroke target {self.stroke_target_mm[gripper]:g} mm"

    def _goal_overload(self, goals: Mapping[str, np.ndarray], q: np.ndarray, where: str = "the goal") -> str:
        """Why a move to ``goals`` (rad per group) must be refused, or "": at its goal (the other groups where they
        are commanded, ``q``) a joint whose static load exceeds :data:`GOAL_TORQUE_SHARE` of its torque limit (the
        whole limit for a joint of a group that does not move: a task's "start at the ready pose" sends the torso's
        target before the arms', and an arm left at a loaded pose by a planned move would hold 18.1 Nm of its 20
        with the torso at ready; refusing the torso for that left the robot stuck there) and is above its load
        now."""
        now_load = np.abs(self.dynamics.gravity(q))
        goal = q.copy()
        for group, positions in goals.items():
            self.robot.set_group(goal, group, np.asarray(positions, dtype=float))
        goal_load = np.abs(self.dynamics.gravity(goal))
        for g in MOTOR_GROUPS:
            index = self.robot.v_index[g]
            share = GOAL_TORQUE_SHARE if g in goals else 1.0
            limit = share * self.dynamics.torque_limits[g]
            for i in np.flatnonzero((goal_load[index] > limit) & (goal_load[index] > now_load[index] + 1e-6)):
                return (f"at {where} {GROUP_JOINTS[g][i]} would hold {goal_load[index][i]:.1f} Nm against gravity, "
                        f"more than {limit[i]:.1f} Nm ({share:.0%} of its torque limit)")
        return ""

    def _synchronised_moves(self, motions: Mapping[str, JointMotion], goals: Mapping[str, np.ndarray],
                            caps: Mapping[str, np.ndarray | None], rest_at: Mapping[str, np.ndarray] | None = None,
                            straight: bool = False, slowdown: float | None = None) -> MoveTiming:
        """Plan each group's move from its commanded state (or from rest at ``rest_at``) to its goal in ``motions``,
        all finishing together (the slowest one's time); returns its :class:`MoveTiming`. Raises
        :class:`TrajectoryError`. Moves that start at rest are slowed down (all together) until their
        inverse dynamics stay within :data:`MOVE_TORQUE_SHARE` of every torque limit (:meth:`_move_torque_ratio`;
        a ``slowdown`` already found for the same move, in the probes, is taken as it is), and with ``straight``
        run on the straight line in joint space, all groups together
        (:func:`~r1_wbc.control.trajectory.straight_limits`: a planned move's pieces are the straight paths the
        planner routed and checked; a joint target keeps Ruckig's time-synchronised profile, every joint at its own
        limits). A move that starts in motion keeps the configured limits: lower ones would brake it harder than
        Ruckig's own profile from there."""
        if rest_at is None:
            states = {g: (self.q_c[g], self.v_c[g], self.a_c[g]) for g in goals}
        else:
            states = {g: (rest_at[g], np.zeros_like(rest_at[g]), np.zeros_like(rest_at[g])) for g in goals}
        limits: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray] | None] = dict.fromkeys(goals)
        at_rest = all(max(np.abs(v).max(), np.abs(a).max()) < AT_REST for _, v, a in states.values())
        if at_rest and straight:
            order = list(goals)
            sizes = np.cumsum([0] + [len(goals[g]) for g in order])

            def joined(values: Mapping[str, np.ndarray]) -> np.ndarray:
                return np.concatenate([np.asarray(values[g], float) for g in order])

            caps_or_limits = {g: motions[g].max_velocity if caps.get(g) is None
                              else np.minimum(motions[g].max_velocity, caps[g]) for g in order}
            straight = straight_limits(joined(goals) - joined({g: states[g][0] for g in order}),
                                       joined(caps_or_limits), joined({g: motions[g].max_acceleration for g in order}),
                                       joined({g: motions[g].max_jerk for g in order}))
            for k, group in enumerate(order):
                part = slice(sizes[k], sizes[k + 1])
                limits[group] = (straight[0][part], straight[1][part], straight[2][part])

        def start(group: str, slowdown: float, minimum: float | None = None) -> float:
            return motions[group].start(*states[group], goals[group], caps.get(group), minimum, slowdown,
                                        limits[group])

        def plan(slowdown: float) -> float:
            duration = max(start(group, slowdown) for group in goals)
            if len(goals) > 1:
                for group in goals:
                    start(group, slowdown, duration)
            return duration

        if slowdown is not None:
            return MoveTiming(plan(slowdown), slowdown)
        slowdown, ratio = 1.0, 0.0
        duration = plan(slowdown)
        for attempt in range(MOVE_SLOWDOWN_TRIES + 1 if at_rest else 0):  # from motion, lower limits brake harder
            ratio = self._move_torque_ratio(motions, goals, duration)
            if ratio <= 1.0 or slowdown >= MAX_MOVE_SLOWDOWN or attempt == MOVE_SLOWDOWN_TRIES:
                break
            slowdown = min(slowdown * float(np.sqrt(ratio)) * 1.02, MAX_MOVE_SLOWDOWN)
            duration = plan(slowdown)
        return MoveTiming(duration, slowdown, ratio if ratio > 1.0 else 0.0)

    def _overload_warning(self, groups: Sequence[str], what: str, timing: MoveTiming) -> None:
        """A warning event where ``timing`` still overloads a joint at its capped slowdown (the move goes ahead:
        slower than this it would not be, and the PD's share of the torque is what is short)."""
        if timing.overload > 1.0:
            self._events.append(Event(Level.WARNING, ", ".join(groups),
                                      f"{what}: {timing.slowdown:.1f}× slower it still asks {timing.overload:.2f}× "
                                      f"the torque left above gravity within {MOVE_TORQUE_SHARE:.0%} of a limit"))

    def _move_samples(self, motions: Mapping[str, JointMotion], goals: Mapping[str, np.ndarray], duration: float):
        """The configuration, velocity and acceleration (the model's) at samples of the moves planned in
        ``motions`` (the groups of ``goals``; the others at rest where they are commanded), at most
        :data:`MOVE_TORQUE_SAMPLES` of them and at least 10 ms apart; yields ``(t, q, v, a)`` (the arrays reused)."""
        q = self.commanded_configuration()
        velocity, acceleration = np.zeros(self.robot.model.nv), np.zeros(self.robot.model.nv)
        for t in np.linspace(0.0, duration, min(MOVE_TORQUE_SAMPLES, max(int(duration / 0.01), 1)) + 1):
            for group in goals:
                position, v, a = motions[group].trajectory.at_time(float(t))
                self.robot.set_group(q, group, np.array(position))
                velocity[self.robot.v_index[group]], acceleration[self.robot.v_index[group]] = v, a
            yield float(t), q, velocity, acceleration

    def _move_torque_ratio(self, motions: Mapping[str, JointMotion], goals: Mapping[str, np.ndarray],
                           duration: float) -> float:
        """How far the moves planned in ``motions`` overload a joint by their motion: the largest
        ``|τ_i − g_i| / (s·τ_max,i − |g_i|)`` over the samples (:meth:`_move_samples`) where ``|τ_i| > s·τ_max,i``
        and ``|g_i| < s·τ_max,i``, with ``τ = M(q)·a + C(q, v)·v + g(q)``, ``s`` the :data:`MOVE_TORQUE_SHARE`; 0 if
        none does. From rest, slowing the moves down ``k`` times divides ``τ − g`` by ``k²``: ``k = √ratio`` brings
        them within the share. (Where gravity alone is beyond the share, slowing down does not help: see
        :meth:`_path_load`.)"""
        index = self._motor_v_index
        bound = MOVE_TORQUE_SHARE * self._motor_torque_limits
        worst = 0.0
        for _, q, velocity, acceleration in self._move_samples(motions, goals, duration):
            torque = self.dynamics.inverse_dynamics(q, velocity, acceleration)[index]
            over = np.abs(torque) > bound
            if over.any():
                gravity = self.dynamics.gravity(q)[index]
                over &= np.abs(gravity) < bound
                if over.any():
                    worst = max(worst, float((np.abs(torque - gravity)[over] / (bound - np.abs(gravity))[over]).max()))
        return worst

    def _path_load(self, motions: Mapping[str, JointMotion], goals: Mapping[str, np.ndarray], duration: float,
                   share: float) -> str:
        """Where the moves planned in ``motions`` pass through a pose whose static load ``|g_i(q)|`` exceeds
        ``share`` of a joint's torque limit, and more than at the start (the motors could not hold the path,
        slowly or not), or ""."""
        index, limit = self._motor_v_index, self._motor_torque_limits
        start = None
        for t, q, _, _ in self._move_samples(motions, goals, duration):
            load = np.abs(self.dynamics.gravity(q)[index]) / limit
            if start is None:
                start = load
            worst = int(np.argmax(load - np.maximum(start, share)))
            if load[worst] > max(start[worst], share) + 1e-3:
                return (f"{self._motor_joints[worst]} would hold {load[worst]:.0%} of its torque limit against "
                        f"gravity {t:.2f} s into the move (allowed: {share:.0%})")
        return ""

    def _probed_contact(self, goals: Mapping[str, np.ndarray], duration: float, q: np.ndarray,
                        clearance: float, rest_at: Mapping[str, np.ndarray] | None = None) -> str:
        """Where the moves to ``goals`` already planned in the probes (``duration`` s; from the commanded positions,
        or from ``rest_at``; sampled, the other groups where they are commanded, ``q``) bring a listed collision
        pair nearer than ``clearance`` (m), or "". The moves do not route around anything."""
        if self.self_collisions is None:
            return ""

        def set_positions(configuration: np.ndarray, t: float) -> None:
            for group in goals:
                sample = self._probes[group].trajectory.at_time(min(t, duration))[0]
                self.robot.set_group(configuration, group, np.array(sample))

        origin = self.q_c if rest_at is None else rest_at
        span = max(float(np.abs(np.asarray(goal) - origin[group]).max()) for group, goal in goals.items())
        return self.self_collisions.check_move(q.copy(), set_positions, duration, span, clearance)  # q stays

    def _set_joint_target(self, target: JointTarget, directives: Mapping[str, Directive]) -> str:
        """Move a group to a joint target along a jerk-limited trajectory."""
        group = target.group
        self._check_accepted(group, f"{group} joint target", directives)
        if self.modes[group] == Mode.FREE_DRIVE:
            raise CommandError(f"{group} is in free-drive: leave it before sending joint targets")
        q = self.robot.configuration({g: self.q_c[g] for g in MOTOR_GROUPS})  # the commanded configuration
        goals, caps = {group: np.asarray(target.positions, float)}, {group: target.velocity_cap}
        refusal = self._goal_overload(goals, q)
        if refusal:
            raise CommandError(f"{group} joint target refused: {refusal}")
        try:  # planned in the probes first: the move under way goes on if this one cannot be planned
            timing = self._synchronised_moves(self._probes, goals, caps)
        except TrajectoryError as exc:
            raise CommandError(f"{group} joint target refused: {exc}") from None
        duration = timing.duration
        contact = self._probed_contact(goals, duration, q, JOINT_MOVE_CLEARANCE)
        if contact:  # a warning, not a refusal: refusing the way back to ready would leave the arm with no way back
            self._events.append(Event(Level.WARNING, group, f"joint move: {contact}"))
        self._drop_hand_over(group)
        if group in ARMS:
            self.hand_targets[group] = None
        try:  # as the probe (Ruckig is deterministic)
            self._synchronised_moves(self.motions, goals, caps, slowdown=timing.slowdown)
        except TrajectoryError as exc:
            self._safe_hold(group)
            raise CommandError(f"{group} joint target: {exc}; holding") from None
        self._overload_warning([group], "joint move", timing)
        self.modes[group] = Mode.JOINT_MOVE
        self.stops[group].active = False
        self.notes[group] = target.note
        return f"{group}: joint move of {duration:.2f} s" + (f" ({target.note})" if target.note else "")

    def _set_planned_move(self, move: PlannedMove, directives: Mapping[str, Directive]) -> str:
        """Move the groups of ``move`` through its vias to its goal together (see :class:`PlannedMove`); refused,
        with nothing changed, where a group may not move, a via or the goal is outside the operational ranges or
        overloads a joint, or a piece of the joint path passes nearer than :data:`PLANNED_PATH_CLEARANCE` between a
        listed pair or through a pose whose static load is beyond :data:`PLANNED_PATH_LOAD` of a limit (and more
        than at its start)."""
        groups = [g for g in MOTOR_GROUPS if g in move.positions]
        if not groups or len(groups) != len(move.positions):
            raise CommandError(f"planned move of {sorted(move.positions)}: expected some of {', '.join(MOTOR_GROUPS)}")
        for group in groups:
            self._check_accepted(group, f"{group} planned move", directives)
            if self.modes[group] == Mode.FREE_DRIVE:
                raise CommandError(f"planned move refused: {group} is in free-drive")
        legs = [self._planned_positions(via, groups, f"via {k + 1}") for k, via in enumerate(move.vias)]
        legs.append(self._planned_positions(move.positions, groups, "goal"))
        q = self.commanded_configuration()
        origin: dict[str, np.ndarray] | None = None
        timings: list[MoveTiming] = []
        for k, goals in enumerate(legs):
            what = f"via {k + 1}" if k < len(move.vias) else "the goal"
            try:
                timings.append(self._synchronised_moves(self._probes, goals, {}, origin, straight=True))
            except TrajectoryError as exc:
                raise CommandError(f"planned move refused: to {what}: {exc}") from None
            duration = timings[-1].duration
            refusal = (self._goal_overload(goals, q, what)
                       or self._path_load(self._probes, goals, duration, PLANNED_PATH_LOAD)
                       or self._probed_contact(goals, duration, q, PLANNED_PATH_CLEARANCE, origin))
            if refusal:
                raise CommandError(f"planned move refused: {refusal}" + (f" (on the way to {what})" if move.vias
                                                                         else ""))
            origin = goals
        # as the probes: Ruckig is deterministic
        self._synchronised_moves(self.motions, legs[0], {}, straight=True, slowdown=timings[0].slowdown)
        if self._hand_over is not None and not self._hand_over.groups & set(groups):
            self._events.append(Event(Level.WARNING, ", ".join(sorted(self._hand_over.groups)),
                                      "the planned move under way ends where its present leg does: replaced"))
        for group in groups:
            self._drop_hand_over(group)
            if group in ARMS:
                self.hand_targets[group] = None
            self.modes[group] = Mode.JOINT_MOVE
            self.stops[group].active = False
            self.frozen.discard(group)
            self.notes[group] = move.note
        self._hand_over = _HandOver(frozenset(groups), tuple(move.targets), legs=legs[1:],
                                    slowdowns=[timing.slowdown for timing in timings[1:]], via=legs[0])
        for k, timing in enumerate(timings):
            self._overload_warning(groups, f"planned move, to {'the goal' if k == len(legs) - 1 else f'via {k + 1}'}",
                                   timing)
        through = f" through {len(move.vias)} via{'s' if len(move.vias) > 1 else ''}" if move.vias else ""
        return (f"planned move of {', '.join(groups)}{through}: {sum(t.duration for t in timings):.2f} s"
                + (f" ({move.note})" if move.note else ""))

    def _planned_positions(self, positions: Mapping[str, np.ndarray], groups: Sequence[str],
                           what: str) -> dict[str, np.ndarray]:
        """A planned move's ``positions`` of exactly ``groups``, each finite and inside its operational range; or
        :class:`CommandError` naming ``what`` they are (a via, the goal)."""
        if sorted(positions) != sorted(groups):
            raise CommandError(f"planned move refused: its {what} is of {sorted(positions)}, its goal of "
                               f"{sorted(groups)}")
        checked = {}
        for group in groups:
            limits = self.config.group(group)
            value = np.asarray(positions[group], float)
            if (value.shape != (self.robot.group_size(group),) or not np.isfinite(value).all()
                    or np.any(value < limits.array("position_lower") - 1e-9)
                    or np.any(value > limits.array("position_upper") + 1e-9)):
                raise CommandError(f"planned move refused: {group} {what} {np.round(value, 4).tolist()} is not "
                                   f"{self.robot.group_size(group)} finite positions inside the operational range")
            checked[group] = value.copy()  # kept in the hand-over: the caller's arrays may change
        return checked

    def _drop_hand_over(self, group: str) -> None:
        """A planned move's targets are not recorded once anything else is asked of one of its groups, and a hand
        target waiting for the group's stop is forgotten."""
        if self._hand_over is not None and group in self._hand_over.groups:
            self._hand_over = None
        self._ik_after_stop.discard(group)

    def _take_target(self, arm: str, target: PoseTarget | None, directives: Mapping[str, Directive]) -> None:
        """The IK takes a hand target that waited for ``arm``'s joint move to end."""
        if target is None:
            return
        try:
            self._set_hand_target(target, directives)
        except CommandError as exc:
            self._events.append(Event(Level.WARNING, arm, f"hand target after the joint move: {exc}"))

    def _next_leg(self) -> None:
        """Once every group of a planned move has come to rest at a via, they move on to the next via or the goal
        (from rest there, as the probes were planned and checked when the move was accepted). A group no longer
        holding at rest at the via (taken by something else meanwhile) ends the planned move: its groups hold."""
        hand_over = self._hand_over
        if hand_over is None or hand_over.arrived != hand_over.groups or not hand_over.legs:
            return
        groups = ", ".join(sorted(hand_over.groups))
        away = [g for g in hand_over.groups
                if self.modes[g] != Mode.HOLD or g in self.frozen or self.stops[g].active
                or max(np.abs(self.v_c[g]).max(), np.abs(self.a_c[g]).max()) >= AT_REST
                or np.abs(self.q_c[g] - hand_over.via[g]).max() > VIA_AT]
        if away:
            self._hand_over = None
            self._events.append(Event(Level.WARNING, groups, f"planned move ended at a via: {', '.join(away)} no "
                                                             f"longer holding there"))
            return
        goals = hand_over.legs.pop(0)
        try:
            self._synchronised_moves(self.motions, goals, {}, straight=True, slowdown=hand_over.slowdowns.pop(0))
        except TrajectoryError as exc:
            self._hand_over = None
            for group in goals:
                self._safe_hold(group)
            self._events.append(Event(Level.WARNING, groups, f"planned move ended at a via: {exc}; holding"))
            return
        for group in goals:
            self.modes[group] = Mode.JOINT_MOVE
        hand_over.via = goals
        hand_over.arrived.clear()

    def _arrive(self, directives: Mapping[str, Directive]) -> None:
        """Once every group of the planned move has arrived, they hold there, each hand's target recorded as the
        one it holds; targets sent for its arms meanwhile go to the IK from there. The IK is not asked to polish
        the plan's residual (under 1 µm in the model): its centre-of-mass task would pull the hand off by
        millimetres, and through the torso's redundancy further (a drift measured at 20 mm)."""
        hand_over = self._hand_over
        if hand_over is None or hand_over.arrived != hand_over.groups:
            return
        self._hand_over = None
        for target in hand_over.targets:
            self.hand_targets[target.arm] = target
        self._events.append(Event(Level.INFO, ", ".join(sorted(hand_over.groups)), "planned move arrived"))
        for arm, target in hand_over.following.items():
            self._take_target(arm, target, directives)

    @property
    def planned_targets(self) -> dict[str, PoseTarget]:
        """The hand targets of the planned move under way, by arm (the hands' targets when it arrives)."""
        return {} if self._hand_over is None else {t.arm: t for t in self._hand_over.targets}

    def _set_torso_twist(self, twist: TorsoTwist, directives: Mapping[str, Directive], now: float) -> str:
        """Move ``torso_link4`` at ``twist`` (velocity mode), continuing from the torso's commanded state."""
        self._check_accepted("torso", "torso twist", directives)
        self._drop_hand_over("torso")
        if self.modes["torso"] != Mode.VELOCITY:
            self.torso_ramp.start(self.v_c["torso"], self.a_c["torso"])
            self.modes["torso"] = Mode.VELOCITY
            self.stops["torso"].active = False
        self.torso_twist = np.array([twist.vx, twist.vz, twist.wy, twist.wz])
        self.torso_twist_at = now
        return f"torso: twist {self.torso_twist.tolist()}"

    def _step_torso_velocity(self, now: float, period: float) -> None:
        """One period of the torso's velocity mode (see the module docstring)."""
        limits, index = self.config.group("torso"), self.robot.v_index["torso"]
        twist = self.torso_twist if now - self.torso_twist_at <= self.config.safety.stream_timeout else np.zeros(4)
        jacobian = self.robot.frame_jacobian(self.commanded_configuration(), TORSO_FRAME)[TORSO_TWIST_ROWS, :][:, index]
        wanted = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + TORSO_DAMPING**2 * np.eye(4), twist)
        q = self.q_c["torso"]
        braking = braking_speed(np.where(wanted > 0.0, limits.array("position_upper") - q,
                                         q - limits.array("position_lower")),
                                self.accel_limit["torso"], limits.array("jerk"))
        wanted = np.sign(wanted) * np.minimum(np.abs(wanted), np.minimum(braking, self.velocity_limit["torso"]))
        self.torso_ramp.set_target(wanted)
        velocity, acceleration = self.torso_ramp.step(period)
        self.q_c["torso"] = np.clip(q + velocity * period, limits.position_lower, limits.position_upper)
        self.v_c["torso"], self.a_c["torso"] = velocity, acceleration
        if not twist.any() and np.all(np.abs(velocity) < AT_REST):
            self._hold("torso", self.q_c["torso"])

    def _set_hand_target(self, target: PoseTarget, directives: Mapping[str, Directive]) -> str:
        """Approach a hand pose (in its frame: base_link or torso_link4) along a jerk-limited path, solved by the
        whole-body IK each tick. The smoothing runs in the target's frame; a target in another frame than the one
        before restarts it from rest at the hand's current pose there."""
        arm = target.arm
        self._check_accepted(arm, f"{arm} pose target", directives)
        if self.modes[arm] == Mode.FREE_DRIVE:
            raise CommandError(f"{arm} is in free-drive: leave it before sending pose targets")
        self.held_in_world.discard(arm)
        where = np.array2string(target.pose[:3, 3], precision=3)
        hand_over = self._hand_over
        if hand_over is not None and arm in hand_over.groups and self.modes[arm] == Mode.JOINT_MOVE:
            # A planned move under way ends first: stopped mid-way, each group along its own stop, the torso ran on
            # far enough to take the hand 32 cm off the path, where the IK stalled at its torque limit
            hand_over.following[arm] = target
            return f"{arm}: pose target {where} m, from where the planned move arrives"
        moving = max(np.abs(self.v_c[arm]).max(), np.abs(self.a_c[arm]).max()) > AT_REST
        if arm in self._ik_after_stop or (self.modes[arm] == Mode.JOINT_MOVE and moving):
            # An arm in a joint move stops along its jerk-limited stop, and the IK takes the target from rest: the IK's
            # steps are not acceleration-limited, so entered at speed its v_des would jump
            if arm not in self._ik_after_stop:
                self._brake(arm)
            if self.modes[arm] == Mode.JOINT_MOVE:
                self.hand_targets[arm] = target
                self._ik_after_stop.add(arm)
                return f"{arm}: pose target {where} m, once its joint move has stopped"
        self._drop_hand_over(arm)
        if not any(mode == Mode.IK for mode in self.modes.values()):
            self.ik.reset(self.q_c)
            self._ik_world = self.base_pose.copy()
            self._ik_owed = 0.0
        planned = self._hand_over.groups if self._hand_over is not None else frozenset()  # held at a via
        for group in MOTOR_GROUPS:
            accepted = not directives.get(group, RUN).refuse and group not in planned
            if self.modes[group] != Mode.IK and accepted and (self.modes[group] == Mode.HOLD or group == arm):
                self._enter_ik(group)
                self.ik.set_external(group, None)
                if group in ARMS:  # a hand joining the IK starts smoothing from where it is
                    self._reset_smoother(group, target.frame if group == arm else BASE_FRAME)
        if self.smoother_frames[arm] != target.frame:
            self._reset_smoother(arm, target.frame)
        self.hand_targets[arm] = target
        try:
            self.smoothers[arm].set_target(target.pose)
        except TrajectoryError as exc:
            self._safe_hold(arm)
            raise CommandError(f"{arm} pose target: {exc}; holding") from None
        self._settled_time = 0.0
        return f"{arm}: pose target {where} m"

    def _set_hold_in_world(self, command: HoldInWorld, directives: Mapping[str, Directive]) -> str:
        """Hold ``command.arm``'s hand where it is commanded now, in odom (the base may move under it), or, ended,
        where it is in base_link; the IK tracks either."""
        arm = command.arm
        if arm not in ARMS:
            raise CommandError(f"unknown arm {arm!r}; arms: {', '.join(ARMS)}")
        if not command.enabled and arm not in self.held_in_world:
            return f"{arm}: not held in the world"
        hand = self.robot.frame_pose(self.commanded_configuration(), GRIPPER_FRAMES[arm]).homogeneous
        if command.enabled:
            message = self._set_hand_target(PoseTarget(arm, self.base_pose @ hand, False, ODOM_FRAME), directives)
            self.held_in_world.add(arm)
            return f"{message}: held in {ODOM_FRAME} while the base moves"
        message = self._set_hand_target(PoseTarget(arm, hand, False, BASE_FRAME), directives)
        return f"{message}: no longer held in the world, held in {BASE_FRAME}"

    # --- the supervisor's directives --------------------------------------------------------------------

    def _hold(self, group: str, pose: np.ndarray) -> None:
        """Hold ``group`` at ``pose`` (rad), at rest from this tick (callers: where a motion ended at rest)."""
        self.stops[group].active = False
        self.q_c[group] = pose.copy()
        self.v_c[group][:] = 0.0
        self.a_c[group][:] = 0.0
        self.modes[group] = Mode.HOLD

    def hold_measured(self, group: str, state: RobotState, clip: bool = False, sent: np.ndarray | None = None) -> None:
        """Hold ``group`` at its measured pose (clipped into the URDF's range, which a joint against its end stop
        reads micro-radians past), as at start. A joint outside its operational range returns inside
        along a jerk-limited move (``p_des`` starts where the joint is: no jump), unless ``clip`` (the set point
        of disabled motors, which follows the measured pose clipped into the range). ``sent``: the ``p_des`` last
        sent, where the group was commanded until now: the start lies no further outside the range than it (the
        joint may have drifted on since, by micro-radians: kp times that is nothing, and the output guard allows
        a p_des outside the range only as far out as the previous one)."""
        limits = self.config.group(group)
        measured = np.clip(state.position(group), self.hard_lower[group], self.hard_upper[group])  # see FREE_DRIVE
        inside = np.clip(measured, limits.position_lower, limits.position_upper)
        start = measured
        if sent is not None:
            start = np.clip(measured, np.minimum(limits.position_lower, sent), np.maximum(limits.position_upper, sent))
        self._hold(group, inside if clip else start)
        if not clip and not np.array_equal(inside, start):
            self._replan(group, inside)

    def _safe_hold(self, group: str) -> None:
        """End ``group``'s motion, hand target or free-drive where it is commanded: it comes to rest along its
        jerk-limited stop and holds where that ends."""
        self.frozen.discard(group)
        self.paused_with.discard(group)
        self._drop_hand_over(group)
        if group in ARMS:
            self.hand_targets[group] = None
            self.held_in_world.discard(group)
        self.modes[group] = Mode.HOLD
        self._come_to_rest(group)

    def _come_to_rest(self, group: str) -> None:
        """Start ``group``'s time-optimal jerk-limited stop from its commanded state; :meth:`step` samples it
        (nothing to do at rest). Its mode is the caller's business."""
        stop = self.stops[group]
        stop.active = False
        if max(np.abs(self.v_c[group]).max(), np.abs(self.a_c[group]).max()) < AT_REST:
            self.v_c[group][:] = 0.0
            self.a_c[group][:] = 0.0
            return
        try:
            stop.start(self.q_c[group], self.v_c[group], self.a_c[group])
        except TrajectoryError as exc:  # no jerk-limited stop: stand still (the one-tick stop)
            self._events.append(Event(Level.ERROR, group, f"{exc}; standing still"))
            self.v_c[group][:] = 0.0
            self.a_c[group][:] = 0.0
            return
        if stop.clipped:
            self._events.append(Event(Level.WARNING, group, "stopping at a joint limit: the stop's path was clipped"))

    def _freeze(self, group: str) -> None:
        """Pause ``group``: it comes to rest along its jerk-limited stop; its mode and target stay for
        :meth:`_unfreeze`. The other groups under the IK with it pause too (:attr:`paused_with`), and resume when no
        group under the IK is paused by its own directive. A planned move's group ends the planned move instead: resumed
        alone it would leave the path that was checked, so it holds where it stops, and the move's other groups brake to
        rest."""
        self.frozen.add(group)
        self._come_to_rest(group)
        if self.modes[group] == Mode.IK:  # one whole-body motion: it pauses as a whole, and resumes so
            for other in self._ik_companions(group):
                self.frozen.add(other)
                self.paused_with.add(other)
                self._come_to_rest(other)
        hand_over = self._hand_over
        if hand_over is None or group not in hand_over.groups:
            return
        self._hand_over = None
        self._events.append(Event(Level.WARNING, ", ".join(sorted(hand_over.groups)),
                                  f"planned move ended: {group} paused; its groups hold where they stop"))
        if self.modes[group] == Mode.JOINT_MOVE:
            self.modes[group] = Mode.HOLD  # the stop under way ends at rest, held there
        for other in hand_over.groups - {group}:
            if self.modes[other] == Mode.JOINT_MOVE and other not in self.frozen:
                self._brake(other)

    def _ik_companions(self, group: str) -> list[str]:
        """The other groups moving under the IK with ``group`` (not paused, not stopping): one whole-body motion,
        whose QP would otherwise turn the torso sharply to serve the remaining targets alone (issue 14: the torso's
        acceleration stepped by 10 × j_max·period when an arm's feedback went stale mid-reach)."""
        return [other for other in MOTOR_GROUPS if other != group and self.modes[other] == Mode.IK
                and other not in self.frozen and other not in self.stopped]

    def _ik_paused(self) -> bool:
        """Whether a group under the IK is paused by its own directive (the others are paused with it)."""
        return any(self.modes[group] == Mode.IK and group not in self.paused_with for group in self.frozen)

    def _end_ik_together(self, group: str) -> None:
        """Where ``group``'s motion under the IK ends (stopped, yielded, disabled), the motion of the groups under the
        IK with it ends too: each comes to rest along its jerk-limited stop and holds where that ends (their hand
        targets dropped, as :meth:`_safe_hold`)."""
        if self.modes[group] != Mode.IK:
            return
        for other in [*self._ik_companions(group), *(self.paused_with - {group})]:
            self._safe_hold(other)

    def _unfreeze(self, group: str) -> None:
        """Resume a paused ``group`` from its commanded state (at rest, or still stopping): a joint move is
        re-planned to its target, a hand's smoothed target restarts from rest at the hand's commanded pose, the torso's
        velocity ramp continues (``p_des``, ``v_des`` and the acceleration continuous)."""
        self.frozen.discard(group)
        self.paused_with.discard(group)
        self.stops[group].active = False
        if self.modes[group] == Mode.VELOCITY:
            self.torso_ramp.start(self.v_c[group], self.a_c[group])
        elif self.modes[group] == Mode.JOINT_MOVE:
            self._replan(group, np.array(self.motions[group].inp.target_position))
        elif self.modes[group] == Mode.IK:
            self._enter_ik(group)  # from rest where it stood
            self.ik.set_external(group, None)
            if group in ARMS and self.hand_targets[group] is not None:
                self._reset_smoother(group, self.hand_targets[group].frame)
                self._retarget(group, self.hand_targets[group].pose)

    def _replan(self, group: str, target: np.ndarray) -> None:
        """Joint move of ``group`` from its commanded state to ``target``; if Ruckig cannot plan it, hold."""
        try:
            self.motions[group].start(self.q_c[group], self.v_c[group], self.a_c[group], target)
            self.modes[group] = Mode.JOINT_MOVE
            self.stops[group].active = False
        except TrajectoryError:
            self._safe_hold(group)

    def _retarget(self, arm: str, pose: np.ndarray) -> None:
        """New smoothed target for ``arm``'s hand; if Ruckig cannot plan it, hold the arm."""
        try:
            self.smoothers[arm].set_target(pose)
        except TrajectoryError:
            self._safe_hold(arm)

    def _rehold(self, group: str, state: RobotState) -> None:
        """Move the held ``p_des`` to the measured pose along a jerk-limited move (after a stop, where the group
        may have sagged): nothing pulls the arm back, and ``p_des`` stays continuous (the move starts from the
        commanded state, also where the stop is still under way)."""
        limits = self.config.group(group)
        target = np.clip(state.position(group), limits.position_lower, limits.position_upper)
        self._safe_hold(group)
        self._replan(group, target)

    def _brake(self, group: str) -> None:
        """End ``group``'s motion along the time-optimal jerk-limited stop from its commanded state.

        A joint move is re-planned to the point where the stop comes to rest (clipped into the joint limits); a
        hand under the IK gets, as its new target, the pose where its smoothed target comes to rest."""
        self._drop_hand_over(group)
        if self.modes[group] == Mode.JOINT_MOVE:
            limits = self.config.group(group)
            stop = stopping_point(self.q_c[group], self.v_c[group], self.a_c[group], self.accel_limit[group],
                                  self.motions[group].max_jerk)
            self._replan(group, np.clip(stop, limits.position_lower, limits.position_upper))
        elif group in ARMS and self.modes[group] == Mode.IK and self.hand_targets[group] is not None:
            smoother = self.smoothers[group]
            inp = smoother.motion.inp
            stop = stopping_point(smoother.state, smoother.velocity, smoother.acceleration,
                                  np.asarray(inp.max_acceleration), np.asarray(inp.max_jerk))
            pose = np.eye(4)
            pose[:3, :3] = smoother.reference @ pin.exp3(stop[3:])
            pose[:3, 3] = stop[:3]
            self.hand_targets[group] = PoseTarget(group, pose, self.hand_targets[group].position_only,
                                                  self.hand_targets[group].frame)
            self._retarget(group, pose)

    def _obey(self, group: str, directive: Directive, state: RobotState) -> None:
        """Bring ``group`` to what ``directive`` allows; called every tick, acts on changes of the action."""
        previous = self.actions[group]
        self.actions[group] = action = directive.action
        if action == Action.YIELD:
            if previous != Action.YIELD:
                self._end_ik_together(group)
                self._safe_hold(group)
            return
        if action == Action.FOLLOW:  # disabled motors: p_des on the measured pose, nothing to jump at the enable
            self._end_ik_together(group)
            self._safe_hold(group)
            self.hold_measured(group, state, clip=True)
            self.stopped.discard(group)
            self.lost.discard(group)
            return
        if previous == Action.YIELD:  # back from another node's commands: start over from the measured pose
            self.lost.discard(group)
            self.hold_measured(group, state)
            self.gain_scale[group] = self.config.safety.damped_kp_scale if directive.damped else 1.0
            self.stopped.discard(group)
            if action == Action.STOP:
                self.stopped.add(group)
        elif action == Action.STOP:
            if group not in self.stopped:
                self._end_ik_together(group)
                self._safe_hold(group)
                self.stopped.add(group)
        elif action == Action.PAUSE:
            if directive.damped:  # feedback lost (seconds, a driver restart): the group may sag meanwhile
                self.lost.add(group)
            if group not in self.stopped and group not in self.frozen:
                self._freeze(group)
        elif group in self.stopped or group in self.lost:  # its motion ends: hold where it is measured now
            self.stopped.discard(group)
            self.lost.discard(group)
            self._rehold(group, state)
        elif group in self.frozen and not (group in self.paused_with and self._ik_paused()):
            self._unfreeze(group)
        if directive.brake and action == Action.RUN:
            self._brake(group)

    def _ramp_gains(self, group: str, directive: Directive, period: float) -> None:
        """kp scale: linear in time between 1 and ``damped_kp_scale`` over ``gain_ramp_time`` (a slow loop ramps no
        slower; one tick advances it by at most :data:`GAIN_RAMP_STEP`)."""
        safety = self.config.safety
        target = safety.damped_kp_scale if directive.damped else 1.0
        rate = min(period, GAIN_RAMP_STEP) / safety.gain_ramp_time * (1.0 - safety.damped_kp_scale)
        scale = self.gain_scale[group]
        self.gain_scale[group] = scale + min(max(target - scale, -rate), rate)

    def retune(self, config: R1Config) -> None:
        """Take ``config`` (which differs from the running one in live keys only): its gains (kp, kd and an arm's
        free-drive kd) ramp linearly from those in use to the new ones over ``safety.gain_ramp_time`` (one tick
        advances a ramp by at most :data:`GAIN_RAMP_STEP`), so the motor torque does not step; before
        :meth:`start`, they apply at once."""
        self.config = config
        for group in MOTOR_GROUPS:
            target = self._configured_gains(group)
            start = self._gains(group)
            if not self.started:
                self._set_gains(group, target)
            elif not np.array_equal(start, target):
                self._gain_ramps[group] = (start, target, 0.0)

    @property
    def gains_ramping(self) -> bool:
        """Whether a configured gain is still on its way to a new value (:meth:`retune`)."""
        return bool(self._gain_ramps)

    def _configured_gains(self, group: str) -> np.ndarray:
        section = self.config.group(group)
        gains = [section.array("kp"), section.array("kd")]
        if group in ARMS:
            gains.append(section.array("free_drive_kd") if section.free_drive_kd
                         else np.zeros(self.robot.group_size(group)))
        return np.concatenate(gains)

    def _gains(self, group: str) -> np.ndarray:
        return np.concatenate([self.kp[group], self.kd[group], *([self.free_drive_kd[group]] if group in ARMS
                                                                   else [])])

    def _set_gains(self, group: str, gains: np.ndarray) -> None:
        n = self.robot.group_size(group)
        self.kp[group], self.kd[group] = gains[:n].copy(), gains[n:2 * n].copy()
        if group in ARMS:
            self.free_drive_kd[group] = gains[2 * n:].copy()

    def _advance_gain_ramp(self, group: str, period: float) -> None:
        """Gains ``from + s·(to − from)``, ``s`` the share of ``safety.gain_ramp_time`` elapsed (exactly ``to`` at
        the end)."""
        if group not in self._gain_ramps:
            return
        start, target, elapsed = self._gain_ramps[group]
        elapsed += min(period, GAIN_RAMP_STEP)
        share = elapsed / self.config.safety.gain_ramp_time
        if share >= 1.0:
            self._set_gains(group, target)
            del self._gain_ramps[group]
        else:
            self._set_gains(group, start + share * (target - start))
            self._gain_ramps[group] = (start, target, elapsed)

    # --- the tick ---------------------------------------------------------------------------------------

    def step(self, state: RobotState, now: float, period: float, directives: Mapping[str, Directive],
             base_acceleration: np.ndarray | None = None, base_pose: np.ndarray | None = None,
             base_free: bool = False, base_velocity: np.ndarray | None = None) -> ControlOutput:
        """Motor commands for the measured ``state`` (assembled) at ``now`` (s), ``period`` s after the last tick,
        under the supervisor's ``directives`` (a group without one runs); ``base_acceleration`` (m/s², base_link)
        is the base's commanded acceleration, which the feedforward compensates (none: at rest); ``base_pose``
        base_link's pose in odom (4×4, the odometry's at ``now``; none: where it was); ``base_free``: whether hand
        targets in odom may move the base this tick; ``base_velocity`` the base's measured twist (vx, vy m/s, ω
        rad/s, base_link; none: at rest), which places the base at each IK step's own time."""
        if not self.started:
            raise RuntimeError("WholeBodyController.step before start(): no hold pose yet")
        period = min(max(period, 0.0), MAX_PERIOD)
        self._base_acceleration = base_acceleration
        if base_pose is not None:
            self.base_pose = base_pose
        self._base_velocity = np.zeros(3) if base_velocity is None else np.asarray(base_velocity, float)
        self._q_sent = {group: self.q_c[group].copy() for group in MOTOR_GROUPS}  # the p_des of the last tick
        events, self._events = self._events, []
        tilt_event = self.gravity_direction.update(state.imu, now, period)
        if tilt_event is not None:
            events.append(tilt_event)
        self._start_grippers(state)
        for group in (*MOTOR_GROUPS, *GRIPPERS):
            directive = directives.get(group, RUN)
            if group in GRIPPERS:
                if group not in self.stroke_mm:
                    continue
                if directive.action == Action.FOLLOW:  # disabled: the set point follows the measured stroke
                    self.stroke_mm[group] = self.stroke_target_mm[group] = state.stroke_mm[group]
                elif not directive.running and self.actions[group] == Action.RUN:
                    self.stroke_target_mm[group] = self.stroke_mm[group]  # keep the stroke it has
                self.actions[group] = directive.action
            else:
                self._obey(group, directive, state)
                self._ramp_gains(group, directive, period)
                self._advance_gain_ramp(group, period)
        for group in MOTOR_GROUPS:
            mode = self.modes[group]
            if self.actions[group] == Action.YIELD:
                continue
            if self.stops[group].active:  # coming to rest (held, or paused)
                self._step_stop(group, period)
                continue
            if group in self.frozen:
                continue
            if mode == Mode.FREE_DRIVE:  # p_des follows the measured pose (kp is 0), at most at the speed limit per
                # tick: entered from a motion it starts on the commanded path, which the measured pose lags; and inside
                # the URDF's range, which an arm guided against its end stop passes by micro-radians (a soak's e-stop
                # then held it there, out of range, until its reset)
                step = self.velocity_limit[group] * period
                followed = np.clip(state.position(group), self.hard_lower[group], self.hard_upper[group])
                self.q_c[group] = np.clip(followed, self.q_c[group] - step, self.q_c[group] + step)
                self.v_c[group][:] = 0.0
                self.a_c[group][:] = 0.0
            elif mode == Mode.VELOCITY:
                self._step_torso_velocity(now, period)
            elif mode == Mode.JOINT_MOVE:
                sample = self.motions[group].step(period)
                # Inside the range (or no further out than it was): a time-optimal move that starts in motion may
                # overshoot a goal at the range's edge (seen in a soak: 1.6582 against 1.6581)
                limits = self.config.group(group)
                self.q_c[group] = np.clip(sample.position, np.minimum(limits.position_lower, self.q_c[group]),
                                          np.maximum(limits.position_upper, self.q_c[group]))
                self.v_c[group], self.a_c[group] = sample.velocity, sample.acceleration
                if sample.finished:
                    self._hold(group, self.q_c[group])
                    if self._hand_over is not None and group in self._hand_over.groups:
                        self._hand_over.arrived.add(group)
        self._next_leg()
        self._arrive(directives)
        for arm in [arm for arm in self._ik_after_stop if self.modes[arm] != Mode.JOINT_MOVE]:
            self._ik_after_stop.discard(arm)
            self._take_target(arm, self.hand_targets[arm], directives)
        self.base_twist = None
        if any(mode == Mode.IK for mode in self.modes.values()):
            self._step_ik(period, base_free and self._hands_lead_base(now))
        else:
            self.ik.set_base_free(False)
        events += self._events
        self._events = []
        step_mm = self.config.gripper.stroke_rate_mm_s * period
        for gripper, target in self.stroke_target_mm.items():
            self.stroke_mm[gripper] += min(max(target - self.stroke_mm[gripper], -step_mm), step_mm)
        if self.modes != self._reported_modes:
            self._reported_modes = dict(self.modes)
            events.append(Event(Level.INFO, "modes", ", ".join(f"{g} {m.value}" for g, m in self.modes.items())))
        commands, clamped = self._motor_commands(state)
        for joint, (asked, sent) in clamped.items():
            if joint not in self.clamped_joints:  # once per episode of consecutive clamped ticks
                events.append(Event(Level.WARNING, joint, f"feedforward {asked:.2f} Nm beyond the torque limit, "
                                                          f"sent {sent:.2f}"))
        self.clamped_joints = set(clamped)
        return ControlOutput(commands, dict(self.stroke_mm), clamped, tuple(events), self.base_twist,
                             self._hold_limit())

    def _hands_lead_base(self, now: float) -> bool:
        """Whether an arm under the IK tracks a target in odom that came within ``chassis.command_timeout`` (a hand
        held in the world does not move the base)."""
        timeout = self.config.chassis.command_timeout
        return any(self.modes[arm] == Mode.IK and arm not in self.frozen and arm not in self.held_in_world
                   and target is not None and target.frame == ODOM_FRAME and now - self._odom_target_at[arm] <= timeout
                   for arm, target in self.hand_targets.items())

    def _hold_limit(self) -> tuple[float, str]:
        """The share of its twist the base may take while hands are held in the world: 1 while each held hand is
        within :data:`HOLD_SLOW` of its pose, falling linearly to 0 at :data:`HOLD_STOP`; and why."""
        share, reason = 1.0, ""
        for arm in sorted(self.held_in_world):
            if self.modes[arm] != Mode.IK:
                continue
            errors = self.ik.hand_error(arm)
            allowed = min(float(np.clip((stop - error) / (stop - slow), 0.0, 1.0))
                          for error, slow, stop in zip(errors, HOLD_SLOW, HOLD_STOP))
            if allowed < share:
                share = allowed
                reason = (f"hold in world: {arm} {errors[0] * 1e3:.1f} mm and {np.degrees(errors[1]):.2f} deg off "
                          f"its pose in {ODOM_FRAME}")
        return share, reason

    def _step_stop(self, group: str, period: float) -> None:
        """``period`` s further along ``group``'s stop; at its end the group stands still there."""
        sample = self.stops[group].step(period)
        self.q_c[group], self.v_c[group], self.a_c[group] = sample.position, sample.velocity, sample.acceleration

    def _stop_ik_group(self, group: str, period: float) -> None:
        """``group`` leaves the IK this tick along its jerk-limited stop (from the commanded state of the tick before,
        ``period`` s ago), and holds where the stop ends."""
        self._safe_hold(group)
        if self.stops[group].active:
            self._step_stop(group, period)

    def _step_ik(self, period: float, base_free: bool = False) -> None:
        """The IK groups over ``period``. The IK is a discrete integrator whose per-step costs depend on the step,
        so it always steps by the nominal period ``dt``: the whole number of steps nearest the time owed (a late tick
        takes several, at most :data:`MAX_IK_STEPS`; what stays owed is within ±dt/2), and the command is the parabola
        through the IK's last three states evaluated the time still owed after the last: with ``v`` the last step's mean
        velocity and ``a`` the change of it (within the acceleration limits), ``q_c = q_ik + (v + a·(dt + t)/2)·t`` and
        ``v_c = v + a·t`` (within the velocity limits): the mean velocity, half a step behind the parabola's slope, so
        that v_des changes by no more than the IK's velocity does (at the slope, ``v + a·(dt/2 + t)``, an IK
        acceleration turning from +a_max to −a_max stepped the torso's v_des by 2 × a_max·period inside its
        acceleration box). The motion is then the same whatever the tick timing. An infeasible QP ends the motion
        along the jerk-limited stop.

        A jerk-limited tracker between the IK and the commands was tried and withdrawn: where the IK turns sharply
        (the wrist singularity) a follower under the same limits falls up to a radian behind, so the commands
        leave the path the IK checked for collisions and torque.

        The IK's world is base_link where the base stands at each step's own time (the steps are dt apart, the last one
        the time still owed before now: the step's ``base_pose`` moved back under ``base_velocity``); targets in odom
        are expressed there. With ``base_free`` the QP moves the base too, from where it stands now, and
        :attr:`base_twist` is its displacement over the tick's steps divided by their time (the chassis path realises
        it, under its own limits)."""
        dt = self.nominal_period
        self._ik_owed += period
        # The nearest whole number of steps: what is left owed stays within ±dt/2, so a tick a little early or late
        # still takes one step. (Whole steps only, the owed time sat just above zero and a tick 0.1 ms early took
        # none and the next one two, towards one target: the IK's velocity then alternated between 0 and 2×, the
        # torso's feedforward of that acceleration hit its torque limit, and a hand held in the world over ROS,
        # where periods jitter by some 0.5 ms, ended up to 60 mm off.)
        steps = int(np.floor(self._ik_owed / dt + 0.5))
        if steps > MAX_IK_STEPS:  # a stall: the motion is late rather than a jump
            steps, self._ik_owed = MAX_IK_STEPS, MAX_IK_STEPS * dt
        self._ik_owed -= steps * dt
        for group in MOTOR_GROUPS:
            if self.modes[group] != Mode.IK or group in self.frozen:
                self.ik.set_external(group, self.q_c[group])
        in_world = any(target is not None and target.frame == ODOM_FRAME and self.modes[arm] == Mode.IK
                       for arm, target in self.hand_targets.items())
        self.ik.set_base_free(base_free)
        self.ik.rebase()
        # Where the base stands at each step's own time: the last step's is ``now − owed`` (owed within ±dt/2), the
        # ones before it dt apart, from the base's pose now moved back under its measured twist. A target in odom
        # then moves by the base's motion over dt in every step, whatever the tick's period (with the base of the
        # tick's start for all of them, the steps' targets moved by v·period each tick: 10 % of period jitter was
        # 10 % jitter in the IK's velocity, an acceleration noise that the torso's feedforward carried)
        # (With ``base_free`` the QP moves its own base from where the base stands now, in every step.)
        vx, vy, omega = np.zeros(3) if base_free else self._base_velocity
        bases = [self.base_pose @ planar_pose(-vx * back, -vy * back, -omega * back)
                 for back in (self._ik_owed + (steps - 1 - k) * dt for k in range(steps))]
        world = bases[-1] if bases else self.base_pose
        # The base's turn since the last step, which the torso's yaw takes back while a hand keeps a pose in odom
        turned = (np.linalg.inv(world) @ self._ik_world)[:2, :2]
        lead = float(np.arctan2(turned[1, 0], turned[0, 0])) / max(steps, 1) if in_world and not base_free else 0.0
        self._ik_world = world.copy()
        for arm in ARMS:  # a hand without a target turns with the torso while the other keeps its pose in odom
            if self.hand_targets[arm] is None and self.modes[arm] == Mode.IK and arm not in self.frozen:
                frame = TORSO_FRAME if in_world else BASE_FRAME
                if self.ik.target_frame[arm] != frame:
                    self.ik.clear_hand_target(arm, frame)
        for base in bases:
            to_base = np.linalg.inv(base)
            for arm in ARMS:
                target = self.hand_targets[arm]
                if target is None or self.modes[arm] != Mode.IK or arm in self.frozen:
                    continue
                self.smoothers[arm].step(dt)
                pose = self.smoothers[arm].pose()
                self.ik.set_hand_target(arm, to_base @ pose if target.frame == ODOM_FRAME else pose,
                                        target.position_only, target.frame)
            try:
                solved = self._solve_ik({group: (self._v_ik[group], self._a_ik[group]) for group in MOTOR_GROUPS
                                         if self.modes[group] == Mode.IK and group not in self.frozen}, lead)
            except RuntimeError as exc:  # an infeasible QP: stop from the commanded state
                for group in MOTOR_GROUPS:
                    if self.modes[group] == Mode.IK and group not in self.frozen:
                        self._stop_ik_group(group, period)
                self._events.append(Event(Level.ERROR, "ik", f"IK failed, stopping: {exc}"))
                return
            for group in MOTOR_GROUPS:
                if self.modes[group] != Mode.IK or group in self.frozen:
                    continue
                velocity = (solved[group] - self._q_ik[group]) / dt  # over the step: at its middle
                self._a_ik[group] = (velocity - self._v_ik[group]) / dt
                self._q_ik[group], self._v_ik[group] = solved[group], velocity
        if base_free:  # a tick without a step (early) asks what the last one did
            twist = self.ik.base_displacement() / (steps * dt) if steps else self._asked_of_base
            # The last millimetres per second are the arms': the soft pull back within reach would otherwise
            # creep the base on for tens of seconds (1 mm/s) after the hand is there
            if np.hypot(twist[0], twist[1]) < BASE_CREEP[0] and abs(twist[2]) < BASE_CREEP[1]:
                twist = np.zeros(3)
            self.base_twist = self._asked_of_base = twist
        # A target in odom is tracked while the base may move: it never settles into hold
        settled = not any(target is not None and target.frame == ODOM_FRAME for target in self.hand_targets.values())
        owed = self._ik_owed
        for group in MOTOR_GROUPS:
            if self.modes[group] != Mode.IK:
                continue
            if group in self.frozen:  # a paused motion has not settled (it resumes when the pause ends)
                settled = False
                continue
            # The parabola through the IK's last three states, evaluated the time owed after the last one (its
            # acceleration within the joint limits: where a constraint turns the IK sharply, no overshoot).
            acceleration = np.clip(self._a_ik[group], -self.accel_limit[group], self.accel_limit[group])
            velocity = np.clip(self._v_ik[group] + acceleration * owed, -self.velocity_limit[group],
                               self.velocity_limit[group])
            limits = self.config.group(group)
            position = self._q_ik[group] + (self._v_ik[group] + 0.5 * acceleration * (dt + owed)) * owed
            # No further from the last tick's p_des than the speed limit allows over this tick's real period: the IK
            # steps by the nominal period and the parabola's acceleration term adds to it, so a short tick after a
            # long one (jitter) would otherwise step beyond v_max·period (the output guard's bound, which then had to
            # clip it); and a group whose joint move ended this tick, and whose hand target the IK took in the same
            # tick, had already stepped once (a 60-minute soak: one correction in 4.3 million commands)
            reach = self.velocity_limit[group] * period
            position = np.clip(position, self._q_sent[group] - reach, self._q_sent[group] + reach)
            self.q_c[group] = np.clip(position, np.minimum(limits.position_lower, self.q_c[group]),
                                      np.maximum(limits.position_upper, self.q_c[group]))
            # Near the speed limit, no more acceleration towards it than ramping it out at the jerk limit leaves
            # room for (|v| + a²/(2·j_max) ≤ v_max): a jerk-limited move or stop started from this state could not
            # avoid passing the limit (seen in soaks: -5.02 and -5.0097 rad/s against 5 on joint moves after the IK)
            room = np.maximum(SPEED_RESERVE * self.velocity_limit[group] - np.abs(velocity), 0.0)
            cap = np.sqrt(2.0 * self.jerk_limit[group] * room)
            outward = acceleration * velocity > 0.0
            self.v_c[group] = velocity
            self.a_c[group] = np.where(outward, np.clip(acceleration, -cap, cap), acceleration)
            if group in ARMS:
                position_error, orientation_error = self.ik.hand_error(group)
                smoothed = self.hand_targets[group] is None or self.smoothers[group].motion.finished
                settled &= (smoothed and position_error < SETTLED_POSITION
                            and orientation_error < SETTLED_ORIENTATION)
        self._settled_time = self._settled_time + period if settled else 0.0
        if self._settled_time >= SETTLED_TIME:  # the null-space drift that remains comes to rest
            for group in MOTOR_GROUPS:
                if self.modes[group] == Mode.IK:
                    self.modes[group] = Mode.HOLD
                    self._come_to_rest(group)

    def _reset_smoother(self, arm: str, frame: str) -> None:
        """``arm``'s smoothing at rest at the hand's current IK pose in ``frame`` (odom: the IK's world placed where
        the odometry had the base at its last rebase)."""
        pose = self.ik.hand_pose(arm, frame)
        self.smoothers[arm].reset(self._ik_world @ pose if frame == ODOM_FRAME else pose)
        self.smoother_frames[arm] = frame

    def _enter_ik(self, group: str) -> None:
        """``group`` joins the IK from its commanded state (the IK's own state starts there)."""
        self.modes[group] = Mode.IK
        self.stops[group].active = False
        self._q_ik[group] = self.q_c[group].copy()
        self._v_ik[group] = self.v_c[group].copy()
        self._a_ik[group] = self.a_c[group].copy()

    def _solve_ik(self, motion: dict[str, tuple[np.ndarray, np.ndarray]],
                  torso_yaw_lead: float = 0.0) -> dict[str, np.ndarray]:
        """One IK step under the static torque guard; ``motion`` holds the velocity and acceleration of the last
        step of each group the IK moves (``torso_yaw_lead``: :meth:`WholeBodyIK.step`'s; the torso's step stays
        within ``a_max·dt`` of its last velocity). A step that overloads a joint is tried again with the torso
        braking (its fastest jerk-limited slow-down, :func:`~r1_wbc.control.step_limits.braking_acceleration`); if
        that overloads too, every group the IK moves brakes: the motion that led into the overload ends as fast as
        the limits allow, not in one step as it did (42 × a_max·period on an arm). The retry held the torso where
        the IK had it, a one-tick stop: on a two-handed reach its v_des fell from 1.3 rad/s to 0, the feedforward
        asked -117 Nm of torso_joint1 (limit 100), and the simulated R1's torso fell to its joint limit."""
        before = {group: (self._q_ik[group] if group in motion else self.q_c[group]) for group in MOTOR_GROUPS}
        previous: list[dict[str, np.ndarray]] = []  # the static loads at ``before``, computed once, if needed
        # The torso's braking as its motors can do it now: where its motion could come to rest, for the IK's
        # static-load rows and the guard
        reach = self._torso_acceleration(before) if "torso" in motion else None
        base = self.ik.base_displacement()  # the base's (when it is free) is undone with a step not taken
        velocities = {group: velocity for group, (velocity, _acceleration) in motion.items()}
        solved = self.ik.step(torso_yaw_lead, velocities, reach)
        overloaded = self._overloaded(solved, before, previous, reach)
        if overloaded and "torso" in motion:
            # From where the refused step started: the step has moved the IK's configuration (the retry from there
            # took a second step in the same tick, and the arms' velocity doubled: up to 60 × a_max·period)
            self.ik.set_positions({group: before[group] for group in motion})
            self.ik.set_external("torso", self._braked(motion, "torso"))
            self.ik.set_base_displacement(base)
            try:
                solved = self.ik.step(torso_yaw_lead, {g: v for g, v in velocities.items() if g != "torso"})
            finally:
                self.ik.set_external("torso", None)
            overloaded = self._overloaded(solved, before, previous, reach)
        self.torque_limited = overloaded
        if overloaded:
            solved = {group: (self._braked(motion, group) if group in motion else self.q_c[group]).copy()
                      for group in MOTOR_GROUPS}
            self.ik.set_positions(solved)
            self.ik.set_base_displacement(base)
        return solved

    def _torso_acceleration(self, positions: dict[str, np.ndarray]) -> np.ndarray:
        """The torso's acceleration bounds (rad/s²) with every motor group at ``positions``, as the static torque
        guard assumes them for its braking distance: the configured limits scaled by one share ``s``, the largest with
        ``Σ_j |M_ij(q)|·s·a_max,j ≤ TORSO_DYNAMIC_SHARE·(τ_max,i − |g_i(q)|)`` for every torso joint ``i`` (of the
        torque its static load leaves, half for the torso's own acceleration), within
        :data:`TORSO_ACCELERATION_FLOOR` and 1. The IK's torso steps are bounded by them too, and its static-load
        rows reckon the torso's stop with them: a two-handed reach forward and up met the torque limit of
        torso_joint1 in 78 ticks with the configured limits in the box, 2 with these. (Before the QP had the rows,
        bounding the steps by these made the guard refuse the longer braking distance they imply, and a one-handed
        reach stalled 26 cm short.)"""
        for group, values in positions.items():
            self.robot.set_group(self._q_plan, group, values)
        index = self.robot.v_index["torso"]
        load = np.abs(self.dynamics.gravity(self._q_plan)[index])
        inertia = np.abs(self.dynamics.mass_matrix(self._q_plan)[np.ix_(index, index)])
        headroom = np.maximum(self.dynamics.torque_limits["torso"] - load, 0.0)
        limit = self.accel_limit["torso"]
        # One share of the limits for all four joints: their pitch axes are parallel, so one joint's acceleration
        # loads the others (|τ_i| ≤ Σ_j |M_ij|·s·a_max,j)
        share = float(np.min(TORSO_DYNAMIC_SHARE * headroom / (inertia @ limit)))
        return limit * min(max(share, TORSO_ACCELERATION_FLOOR), 1.0)

    def _braked(self, motion: dict[str, tuple[np.ndarray, np.ndarray]], group: str) -> np.ndarray:
        """``group``'s positions after one IK step of its fastest jerk-limited slow-down from ``motion``. The IK's
        own steps are not acceleration-limited, so an acceleration along the motion is dropped rather than ramped
        out (the velocity stays continuous): ramped out at the jerk limit, it carried the torso 0.11 rad/s further
        into the overload that the braking is for."""
        velocity, acceleration = motion[group]
        limit, dt = self.accel_limit[group], self.nominal_period
        acceleration = np.where(acceleration * velocity > 0.0, 0.0, np.clip(acceleration, -limit, limit))
        braking = braking_acceleration(velocity, acceleration, dt, limit, self.jerk_limit[group])
        return self._q_ik[group] + (velocity + braking * dt) * dt

    def _overloaded(self, positions: dict[str, np.ndarray], before: dict[str, np.ndarray],
                    previous: list[dict[str, np.ndarray]], torso_acceleration: np.ndarray | None = None) -> list[str]:
        """Joints a step from ``before`` (the IK's positions) to ``positions`` would overload: whose static gravity
        load exceeds the configured share of their torque limit by more than :data:`OVERLOAD_BAND` at the step's end
        or where the torso's motion could come to rest (its braking distance ahead under ``torso_acceleration``,
        :func:`braking_distance`; none given: the torso does not move), and exceeds its load at ``before`` (a step
        that lowers an overload is taken: refused, a torso braked into the band stayed there, 24 cm short). The
        loads at ``before`` are computed only where needed, once per IK step: ``previous`` holds them for its tries.

        The IK bounds the same loads to first order (its static-load rows); this check is exact, and a step that
        its linearisation let through into such a pose is refused, so that the robot never bends into a pose its
        motors cannot hold with a margin left for the motion itself. Judged at the step's end only, the torso ran
        0.3 rad beyond the share while it braked from 1.3 rad/s (a two-handed reach): its load reached 104 Nm of 100,
        and it fell in the simulated R1. (A step that crossed into the share was refused too, and the braking that
        followed carried the load into the band; with the look-ahead nothing crosses any more, and that rule held a
        one-handed reach 24 cm short of a pose the band allows.)"""
        at_end = self._static_loads(positions)
        at_rest = at_end
        if torso_acceleration is not None:
            velocity = (positions["torso"] - before["torso"]) / self.nominal_period
            ahead = dict(positions, torso=positions["torso"] + braking_distance(velocity, torso_acceleration,
                                                                               self.jerk_limit["torso"]))
            at_rest = self._static_loads(ahead)
        names = []
        for group in MOTOR_GROUPS:
            limit = (1.0 + OVERLOAD_BAND) * self.static_share[group] * self.dynamics.torque_limits[group]
            load = np.maximum(at_end[group], at_rest[group])
            if not np.any(load > limit):
                continue
            if not previous:
                previous.append(self._static_loads(before))
            over = (load > limit) & (load > previous[0][group])
            names.extend(GROUP_JOINTS[group][i] for i in np.flatnonzero(over))
        return names

    def _static_loads(self, positions: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """|g(q)| per motor group (N·m) with the groups at ``positions`` (every motor group)."""
        for group, values in positions.items():
            self.robot.set_group(self._q_plan, group, values)
        gravity = self.dynamics.gravity(self._q_plan)
        return {group: np.abs(gravity[self.robot.v_index[group]]) for group in MOTOR_GROUPS}

    def _motor_commands(self, state: RobotState) -> tuple[dict[str, MotorCommand | None],
                                                          dict[str, tuple[float, float]]]:
        for group in MOTOR_GROUPS:
            index = self.robot.v_index[group]
            self._v_full[index] = self.v_c[group]
            self._a_full[index] = self.a_c[group]
        if self.config.gravity_feedforward:
            felt = self.gravity_direction.vector
            if self._base_acceleration is not None and self.config.base_acceleration_feedforward:
                felt = felt - self._base_acceleration
            tau = self.dynamics.inverse_dynamics(state.q, self._v_full, self._a_full, felt)
            torques, clamped = self.dynamics.group_torques(tau)
        else:
            torques, clamped = self._zeros, {}
        commands: dict[str, MotorCommand | None] = {}
        for group in MOTOR_GROUPS:
            if self.actions[group] == Action.YIELD:
                commands[group] = None
                continue
            free = self.modes[group] == Mode.FREE_DRIVE
            commands[group] = MotorCommand(self.q_c[group].copy(), self.v_c[group].copy(),
                                           self._zeros[group] if free else self.kp[group] * self.gain_scale[group],
                                           self.free_drive_kd[group] if free else self.kd[group],
                                           torques[group].copy(), mode=self.config.motor_mode)
        return commands, clamped

    # --- reporting --------------------------------------------------------------------------------------

    def commanded_configuration(self) -> np.ndarray:
        """The model configuration (Pinocchio layout) at the commanded positions of torso and arms."""
        q = self.robot.neutral()
        for group in MOTOR_GROUPS:
            self.robot.set_group(q, group, self.q_c[group])
        return q

    def ik_status(self, now: float) -> IKStatus:
        """The IK's hand errors and limiting causes at ``now`` (s): computed afresh while a hand has a target, else
        at most every :data:`IDLE_STATUS_PERIOD` (it computes every collision pair's distance)."""
        active = any(target is not None for target in self.hand_targets.values())
        if active or self._ik_status is None or now - self._ik_status[0] >= IDLE_STATUS_PERIOD:
            self._ik_status = (now, self.ik.status(self.torque_limited))
        return self._ik_status[1]
