"""Task files (``tasks/*.yaml``): a named sequence of steps, each with a success criterion and a timeout.

A task file is a mapping with ``name``, an optional ``description`` and ``steps``, a list in which every entry is a
one-key mapping ``{kind: {parameters}}``. The kinds (units: m, rad, s, mm, N):

- ``move_hands``: ``left`` / ``right`` hand goals in ``frame`` (default ``torso_link4``): ``position`` [x, y, z] or
  ``offset`` [dx, dy, dz] from the hand's measured position (frame axes), and ``orientation`` [x, y, z, w] (omitted:
  keep the measured orientation; ``position_only: true``: any orientation). Passes when every hand is within
  ``tolerance_m`` and ``tolerance_rad`` for ``settle_s``. ``plan: true`` sends the goals to the controller's
  ``/r1_wbc/plan_hands`` (a planner must run: ``r1-wbc planner``): torso and arms move there in one planned,
  synchronised joint move, for goals the live IK stalls before; the planner's refusal fails the step. With
  ``move_base: true`` as well (opt-in: the base moves only when asked) the goals stay where they are in the world
  (``odom``, as the frame stood at the step's start): where the planner finds them out of reach from where the base
  stands, the base first drives by the displacement it names (as a ``drive`` step's ``displacement``, at its default
  speeds, and stops), and the planner is asked again from where it stopped (at most three drives), then the planned
  move runs from there; a goal reachable from nowhere the planner found fails the step with its answer. The drives
  count in the step's ``timeout_s``.
- ``move_joints``: ``pose`` (a named pose of the config, ``ready``) or per-group positions (``torso`` 4 values,
  ``left_arm``/``right_arm`` 6, driver order). Passes when every joint is within ``tolerance_rad`` for ``settle_s``.
- ``gripper``: ``left`` / ``right`` stroke (mm, 0–100). Passes within ``tolerance_mm`` for ``settle_s``.
- ``drive``: ``twist`` [vx, vy, ω] for ``duration_s`` (passes when the median measured twist over the last third of
  the duration is within ``tolerance_m_s`` of it), or ``displacement`` [x, y, yaw] relative to the start pose,
  driven closed-loop on odometry at up to ``max_speed`` / ``max_omega`` (passes within ``tolerance_m`` and
  ``tolerance_rad``). Either way the base is stopped at the end.
- ``free_drive``: ``arm`` (``left``/``right``) in free-drive for ``duration_s``, then held where it was left; in the
  simulator an optional ``push`` (``force`` [fx, fy, fz], ``duration_s``, ``start_s`` after free-drive begins) on
  the gripper link. Passes when the mode switched and the hand moved at least ``min_motion_m`` (with a push).
- ``hold``: both arms hold where they are for ``duration_s``; passes when no hand drifts more than ``tolerance_m``.
- ``wait``: ``duration_s``; always passes.

Every step takes an optional ``name`` and ``timeout_s``; ``settle_s`` (default 0.3 s) is how long a reached criterion
must keep holding. Loading validates everything, joint targets against the
configured joint limits and twists against the chassis limits included, and raises :class:`TaskError` naming the
file, the step and the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from r1_wbc.robot.config import ConfigError, R1Config, bounded, read_yaml, validate
from r1_wbc.robot.model import GROUP_JOINTS, MOTOR_GROUPS, REPO_ROOT, TORSO_FRAME, RobotModel

TASKS_DIR = REPO_ROOT / "tasks"
DEMO_TASK = TASKS_DIR / "demo.yaml"

Coordinate = bounded(ge=-10.0, le=10.0)
Vector3 = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
Quaternion = Annotated[list[bounded(ge=-1.0, le=1.0)], Field(min_length=4, max_length=4)]
Side = Literal["left", "right"]


class TaskError(ConfigError):
    """A task file is unreadable or a step in it is invalid; the message names the file, the step and the key."""


class _Schema(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Step(_Schema):
    """Fields every step has. ``timeout_s`` defaults to ``DEFAULT_TIMEOUT_S`` beyond the step's own duration."""

    DEFAULT_TIMEOUT_S: ClassVar[float] = 20.0
    name: str = ""
    timeout_s: bounded(gt=0.0, le=600.0) | None = None
    settle_s: bounded(ge=0.0, le=10.0) = 0.3

    @property
    def kind(self) -> str:
        return STEP_KINDS_BY_TYPE[type(self)]

    @property
    def duration(self) -> float:
        """Seconds the step runs by design (0 for steps that end when their criterion is met)."""
        return float(getattr(self, "duration_s", None) or 0.0)

    @property
    def deadline(self) -> float:
        """Seconds after which the step fails (its timeout)."""
        return self.timeout_s if self.timeout_s is not None else self.duration + self.DEFAULT_TIMEOUT_S

    @property
    def label(self) -> str:
        return self.name or self.kind


class HandGoal(_Schema):
    """One hand's goal: an absolute ``position`` or an ``offset`` from where it is (m), and an ``orientation``
    quaternion (omitted: keep the measured one; ``position_only``: let the IK choose it)."""

    position: Vector3 | None = None
    offset: Vector3 | None = None
    orientation: Quaternion | None = None
    position_only: bool = False

    @model_validator(mode="after")
    def _position_or_offset(self) -> HandGoal:
        if (self.position is None) == (self.offset is None):
            raise ValueError("give exactly one of position [x, y, z] or offset [dx, dy, dz] (m)")
        if self.position_only and self.orientation is not None:
            raise ValueError("position_only: true takes no orientation")
        if self.orientation is not None:
            norm = sum(c * c for c in self.orientation) ** 0.5
            if abs(norm - 1.0) > 1e-3:
                raise ValueError(f"orientation [x, y, z, w] must be a unit quaternion, its norm is {norm:.4f}")
        return self


class MoveHands(Step):
    frame: str = TORSO_FRAME
    left: HandGoal | None = None
    right: HandGoal | None = None
    tolerance_m: bounded(gt=0.0, le=0.1) = 0.005
    tolerance_rad: bounded(gt=0.0, le=1.0) = 0.05
    plan: bool = False
    move_base: bool = False

    @model_validator(mode="after")
    def _some_hand(self) -> MoveHands:
        if self.left is None and self.right is None:
            raise ValueError("give a goal for left, right or both")
        if self.move_base and not self.plan:
            raise ValueError("move_base: true needs plan: true (the planner says where the base should stand)")
        return self

    def goals(self) -> dict[str, HandGoal]:
        """The goals by arm (``left_arm``/``right_arm``)."""
        return {f"{side}_arm": goal for side, goal in (("left", self.left), ("right", self.right)) if goal}


class MoveJoints(Step):
    pose: Literal["ready"] | None = None
    torso: list[bounded(ge=-7.0, le=7.0)] | None = None
    left_arm: list[bounded(ge=-7.0, le=7.0)] | None = None
    right_arm: list[bounded(ge=-7.0, le=7.0)] | None = None
    tolerance_rad: bounded(gt=0.0, le=0.5) = 0.01

    @model_validator(mode="after")
    def _pose_or_groups(self) -> MoveJoints:
        given = [group for group in MOTOR_GROUPS if getattr(self, group) is not None]
        if (self.pose is None) == (not given):
            raise ValueError("give either pose (ready) or positions for torso, left_arm and/or right_arm")
        for group in given:
            n = len(GROUP_JOINTS[group])
            if len(getattr(self, group)) != n:
                raise ValueError(f"{group} needs {n} positions (rad, {', '.join(GROUP_JOINTS[group])}), "
                                 f"got {len(getattr(self, group))}")
        return self

    def targets(self, config: R1Config) -> dict[str, list[float]]:
        """Joint targets by group (rad, driver order)."""
        if self.pose == "ready":
            return {group: list(config.ready_pose[group]) for group in MOTOR_GROUPS}
        return {group: getattr(self, group) for group in MOTOR_GROUPS if getattr(self, group) is not None}


class Gripper(Step):
    left: bounded(ge=0.0, le=100.0) | None = None
    right: bounded(ge=0.0, le=100.0) | None = None
    tolerance_mm: bounded(gt=0.0, le=20.0) = 2.0

    @model_validator(mode="after")
    def _some_gripper(self) -> Gripper:
        if self.left is None and self.right is None:
            raise ValueError("give a stroke (mm) for left, right or both")
        return self

    def strokes(self) -> dict[str, float]:
        """Target strokes (mm) by gripper (``left_gripper``/``right_gripper``)."""
        return {f"{side}_gripper": s for side, s in (("left", self.left), ("right", self.right)) if s is not None}


class Drive(Step):
    twist: Vector3 | None = None
    duration_s: bounded(gt=0.0, le=120.0) | None = None
    displacement: Vector3 | None = None
    max_speed: bounded(gt=0.0, le=1.5) = 0.3
    max_omega: bounded(gt=0.0, le=3.0) = 0.5
    tolerance_m_s: bounded(gt=0.0, le=0.5) = 0.02
    tolerance_m: bounded(gt=0.0, le=0.5) = 0.02
    tolerance_rad: bounded(gt=0.0, le=0.5) = 0.03

    @model_validator(mode="after")
    def _twist_or_displacement(self) -> Drive:
        if self.twist is not None:
            if self.displacement is not None or self.duration_s is None:
                raise ValueError("a twist [vx m/s, vy m/s, omega rad/s] needs duration_s and no displacement")
        elif self.displacement is None or self.duration_s is not None:
            raise ValueError("give either twist with duration_s, or displacement [x m, y m, yaw rad]")
        return self


class Push(_Schema):
    """A force on the gripper link, simulator only (N, s)."""

    force: Annotated[list[bounded(ge=-100.0, le=100.0)], Field(min_length=3, max_length=3)]
    duration_s: bounded(gt=0.0, le=5.0) = 1.0
    start_s: bounded(ge=0.0, le=60.0) = 1.0


class FreeDrive(Step):
    arm: Side
    duration_s: bounded(gt=0.0, le=120.0)
    push: Push | None = None
    min_motion_m: bounded(ge=0.0, le=1.0) = 0.03

    @model_validator(mode="after")
    def _push_inside(self) -> FreeDrive:
        if self.push is not None and self.push.start_s + self.push.duration_s > self.duration_s:
            raise ValueError(f"the push (start_s + duration_s = {self.push.start_s + self.push.duration_s:g} s) "
                             f"must end within duration_s = {self.duration_s:g} s")
        return self


class Hold(Step):
    duration_s: bounded(gt=0.0, le=600.0)
    tolerance_m: bounded(gt=0.0, le=0.1) = 0.003


class Wait(Step):
    duration_s: bounded(gt=0.0, le=600.0)


Step = MoveHands | MoveJoints | Gripper | Drive | FreeDrive | Hold | Wait
STEP_KINDS: dict[str, type[Step]] = {"move_hands": MoveHands, "move_joints": MoveJoints, "gripper": Gripper,
                                      "drive": Drive, "free_drive": FreeDrive, "hold": Hold, "wait": Wait}
STEP_KINDS_BY_TYPE = {cls: kind for kind, cls in STEP_KINDS.items()}


class Task(_Schema):
    """A validated task: ``name``, ``description``, ``steps``; ``source`` is the file it came from."""

    name: str
    description: str = ""
    steps: list[Step]
    source: str = ""


def parse_task(data: Any, source: str, config: R1Config, robot: RobotModel) -> Task:
    """Validate the parsed YAML ``data`` of ``source`` into a :class:`Task`, or raise :class:`TaskError`."""
    if not isinstance(data, dict):
        raise TaskError(f"{source}: the top level must be a mapping with name, description and steps")
    unknown = sorted(set(data) - {"name", "description", "steps"})
    if unknown:
        raise TaskError(f"{source}: unknown key(s) {', '.join(unknown)} (allowed: name, description, steps)")
    name, steps = data.get("name"), data.get("steps")
    if not isinstance(name, str) or not name:
        raise TaskError(f"{source}: name: a non-empty string is required")
    if not isinstance(steps, list) or not steps:
        raise TaskError(f"{source}: steps: a non-empty list of steps is required")
    parsed = [_parse_step(entry, f"{source}: step {i}", config, robot) for i, entry in enumerate(steps, start=1)]
    return Task(name=name, description=str(data.get("description", "")), steps=parsed, source=source)


def _parse_step(entry: Any, where: str, config: R1Config, robot: RobotModel) -> Step:
    kinds = ", ".join(STEP_KINDS)
    if not isinstance(entry, dict) or len(entry) != 1:
        raise TaskError(f"{where}: a step is a mapping with exactly one key, its kind ({kinds}); got {entry!r}")
    ((kind, parameters),) = entry.items()
    if kind not in STEP_KINDS:
        raise TaskError(f"{where}: unknown step kind {kind!r} (allowed: {kinds})")
    if parameters is not None and not isinstance(parameters, dict):
        raise TaskError(f"{where} ({kind}): the parameters must be a mapping of keys to values, got {parameters!r}")
    try:
        step = validate(STEP_KINDS[kind], parameters or {}, f"{where} ({kind})")
    except ConfigError as exc:
        raise TaskError(str(exc)) from None
    problems = _check_against_model(step, config, robot)
    if problems:
        raise TaskError("\n".join(f"{where} ({kind}): {p}" for p in problems))
    return step


def _check_against_model(step: Step, config: R1Config, robot: RobotModel) -> list[str]:
    """What in ``step`` lies outside the configured joint or chassis limits or names an unknown frame."""
    problems = []
    if isinstance(step, MoveHands) and not robot.model.existFrame(step.frame):
        problems.append(f"frame: unknown frame {step.frame!r} (use a frame of the model, e.g. base_link, "
                        f"{TORSO_FRAME})")
    if isinstance(step, MoveJoints) and step.pose is None:
        for group, positions in step.targets(config).items():
            limits = config.group(group)
            for i, value in enumerate(positions):
                if not limits.position_lower[i] <= value <= limits.position_upper[i]:
                    problems.append(f"{group}[{i}] = {value}: allowed range [{limits.position_lower[i]}, "
                                    f"{limits.position_upper[i]}] rad ({GROUP_JOINTS[group][i]})")
    if isinstance(step, Drive):
        chassis = config.chassis
        speed_key, speeds = ("twist", step.twist) if step.twist is not None else ("max_speed", None)
        linear = (speeds[0] ** 2 + speeds[1] ** 2) ** 0.5 if speeds is not None else step.max_speed
        angular = abs(speeds[2]) if speeds is not None else step.max_omega
        if linear > chassis.max_linear_speed:
            problems.append(f"{speed_key}: linear speed {linear:g} m/s beyond chassis.max_linear_speed = "
                            f"{chassis.max_linear_speed:g} m/s")
        if angular > chassis.max_angular_speed:
            problems.append(f"{speed_key}: angular speed {angular:g} rad/s beyond chassis.max_angular_speed = "
                            f"{chassis.max_angular_speed:g} rad/s")
    return problems


def load_task(path: Path | str, config: R1Config, robot: RobotModel) -> Task:
    """Load and validate a task file."""
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        raise TaskError(str(exc)) from None
    return parse_task(data, str(path), config, robot)
