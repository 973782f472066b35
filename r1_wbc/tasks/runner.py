"""Running a task file's steps against a controller, through a :class:`RobotLink` (ROS: ``ros/task_link.py``).

Each step sends its commands, then polls a measurement every ``period`` seconds until its criterion is met, its
duration is over or its timeout passes. The runner stops at the first failed step; the base is sent a zero twist
whenever a drive step ends, however it ends. Errors are in the step's own unit: m for hands and displacements,
rad for joints, mm for grippers, m/s for twists.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin

from r1_wbc.control.commands import CommandError, PoseTarget, in_base, pose_target
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import ARMS, BASE_FRAME, GRIPPER_FRAMES, ODOM_FRAME, RobotModel, matrix_quaternion, planar_pose
from r1_wbc.tasks.schema import Drive, FreeDrive, Gripper, Hold, MoveHands, MoveJoints, Step, Task, Wait

MODE_SWITCH_TIMEOUT = 3.0  # s allowed for the controller to report a requested mode
STOPPED_SPEED = 0.01  # m/s and rad/s under which the base counts as stopped
DISPLACEMENT_GAIN = 1.5  # 1/s, proportional gain of the closed-loop displacement drive
# s after which a target the controller shows no sign of having taken is sent again. The controller's target
# subscriptions are best-effort (they connect to every client), so a message can be lost, for instance while the
# controller stalls under load; a target repeated unchanged at this spacing is a one-shot again, not a stream.
RESEND_AFTER = 1.0  # (hand, joint and gripper targets)
# Drives a move_base step makes at most: the planner's displacement puts the goal at the edge of reach as often as not,
# and a base that stops within the drive's tolerances of it (2 cm, 0.03 rad) may leave it just beyond; the planner is
# asked again from where the base stopped, and the base drives on by what it says.
BASE_REACH_DRIVES = 3


class RobotLink(Protocol):
    """What the runner needs of a robot: measurements and commands (SI units, mm for strokes)."""

    def now(self) -> float: ...
    def sleep(self, seconds: float) -> None: ...
    def configuration(self) -> np.ndarray: ...
    def joint_positions(self, group: str) -> np.ndarray: ...
    def stroke_mm(self, gripper: str) -> float: ...
    def odometry(self) -> tuple[np.ndarray, np.ndarray]: ...  # pose (x, y, yaw), body twist (vx, vy, ω)
    def modes(self) -> dict[str, str]: ...
    def rejections(self) -> tuple[int, str]: ...  # commands the controller rejected since it started, the latest
    def hand_limitation(self, arm: str) -> str: ...  # why the controller says the hand's target is not reached
    def send_hand_target(self, arm: str, frame: str, position: np.ndarray, quaternion_xyzw: np.ndarray) -> None: ...
    def send_joint_target(self, group: str, positions: np.ndarray) -> None: ...
    def send_stroke(self, gripper: str, stroke_mm: float) -> None: ...
    def send_twist(self, twist: np.ndarray) -> None: ...
    def set_free_drive(self, arm: str, enabled: bool) -> str: ...  # "" or why it failed
    # hand targets by arm, (frame, position, quaternion x, y, z, w; zeros: position only), planned and moved to:
    # "" once the move has started, or why not
    def plan_hands(self, targets: dict[str, tuple[str, np.ndarray, np.ndarray]]) -> str: ...
    def check_reach(self, targets: dict[str, tuple[str, np.ndarray, np.ndarray]]) -> Reach: ...
    def push(self, link: str, force: np.ndarray, duration: float) -> bool: ...  # False: no simulator


@dataclass(frozen=True)
class Reach:
    """The planner's answer to "can the hands reach these poses from where the base is?": ``reachable``, its
    ``message`` ("reached", or what stands in the way), and where out of reach the base displacement (x m, y m,
    yaw rad, in ``base_link``) from which they would be reachable (None: none found, or no planner)."""

    reachable: bool
    message: str
    base_displacement: np.ndarray | None = None


@dataclass
class Measurement:
    """The current error of a step against its criterion: ``value`` and ``tolerance`` in ``unit``."""

    value: float
    tolerance: float
    unit: str
    ok: bool
    detail: str = ""
    minimum: bool = False  # the criterion is value ≥ tolerance (a motion that must happen)


@dataclass
class StepResult:
    """How a step ended: ``passed``, its last measurement, its time (s) and a message."""

    index: int
    label: str
    kind: str
    passed: bool
    measurement: Measurement | None
    duration_s: float
    message: str = ""
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        m = self.measurement
        return {"step": self.index, "name": self.label, "kind": self.kind, "passed": self.passed,
                "error": None if m is None else m.value, "tolerance": None if m is None else m.tolerance,
                "unit": None if m is None else m.unit, "detail": "" if m is None else m.detail,
                "criterion": None if m is None else ("error >= tolerance" if m.minimum else "error <= tolerance"),
                "time_s": self.duration_s, "message": self.message, "notes": self.notes}


class StepFailed(Exception):
    """A step did not meet its criterion: timed out, rejected by the controller, or refused."""


Progress = Callable[[int, int, Step, Measurement | None, float], None]


class TaskRunner:
    """Runs the steps of a :class:`Task` in order through ``link``; ``progress`` is called every poll."""

    def __init__(self, link: RobotLink, robot: RobotModel, config: R1Config, progress: Progress | None = None,
                 period: float = 0.05) -> None:
        self.link = link
        self.robot = robot
        self.config = config
        self.progress = progress
        self.period = period
        self._index = 0
        self._total = 0
        self.results: list[StepResult] = []

    def run(self, task: Task, before_step: Callable[[], None] | None = None,
            finished: Callable[[StepResult, int], None] | None = None) -> list[StepResult]:
        """Run every step, calling ``before_step()`` before each and ``finished(result, total)`` after; stop after
        the first that fails. Returns the results of the steps that ran (also in ``self.results`` as they come)."""
        self.results = []
        self._total = len(task.steps)
        for index, step in enumerate(task.steps, start=1):
            if before_step is not None:
                before_step()
            result = self.run_step(index, step)
            self.results.append(result)
            if finished is not None:
                finished(result, self._total)
            if not result.passed:
                break
        return self.results

    def run_step(self, index: int, step: Step) -> StepResult:
        self._index, self._step, self._start = index, step, self.link.now()
        self._rejected = self.link.rejections()[0]
        self._last: Measurement | None = None
        self._notes: list[str] = []
        self._refused = 0
        self._first_refusal = ""
        handler = {MoveHands: self._move_hands, MoveJoints: self._move_joints, Gripper: self._gripper,
                   Drive: self._drive, FreeDrive: self._free_drive, Hold: self._hold, Wait: self._wait}[type(step)]
        try:
            handler(step)
            passed, message = bool(self._last is None or self._last.ok), ""
            if not passed:
                message = f"criterion not met: {format_measurement(self._last)}"
        except StepFailed as exc:
            passed, message = False, str(exc)
        if self._refused:
            self._notes.append(f"{self._refused} twist(s) refused during safety pauses, the first: "
                               f"{self._first_refusal}")
        return StepResult(index, step.label, step.kind, passed, self._last, self.link.now() - self._start,
                          message, self._notes)

    # --- polling ------------------------------------------------------------------------------------------

    def _elapsed(self) -> float:
        return self.link.now() - self._start

    def _poll(self, measurement: Measurement | None) -> None:
        """Record ``measurement``, report progress, fail on a controller rejection or the timeout, then sleep."""
        self._last = measurement if measurement is not None else self._last
        if self.progress is not None:
            self.progress(self._index, self._total, self._step, self._last, self._elapsed())
        count, rejection = self.link.rejections()
        if count != self._rejected:
            if not isinstance(self._step, Drive):
                raise StepFailed(f"the controller rejected a command: {rejection}")
            # A drive step streams twists: one refused (the base paused by a safety hold) is followed by the
            # next; its criterion is judged on the measured motion. Counted and noted, not failed.
            self._first_refusal = self._first_refusal or rejection
            self._refused += count - self._rejected
            self._rejected = count
        if self._elapsed() > self._step.deadline:
            state = f": {format_measurement(self._last)}" if self._last is not None else ""
            raise StepFailed(f"timed out after {self._step.deadline:g} s{state}")
        self.link.sleep(self.period)

    def _until(self, measure: Callable[[], Measurement]) -> None:
        """Poll ``measure`` until its criterion has held for the step's ``settle_s``."""
        since = None
        while True:
            measurement = measure()
            since = (since if since is not None else self.link.now()) if measurement.ok else None
            if since is not None and self.link.now() - since >= self._step.settle_s:
                self._last = measurement
                return
            self._poll(measurement)

    def _for(self, duration: float, measure: Callable[[], Measurement | None],
             during: Callable[[float], None] | None = None) -> None:
        """Poll ``measure`` for ``duration`` seconds, calling ``during(elapsed)`` first each time."""
        start = self.link.now()
        while (elapsed := self.link.now() - start) < duration:
            if during is not None:
                during(elapsed)
            self._poll(measure())
        self._last = measure() or self._last

    def _wait_mode(self, group: str, mode: str) -> None:
        deadline = self.link.now() + MODE_SWITCH_TIMEOUT
        while self.link.modes().get(group) != mode:
            if self.link.now() > deadline:
                raise StepFailed(f"{group} did not report mode {mode} within {MODE_SWITCH_TIMEOUT:g} s "
                                 f"(it reports {self.link.modes().get(group) or 'nothing'})")
            self._poll(None)

    def _resender(self, modes: dict[str, str | None], send: Callable[[str], None]) -> Callable[[bool], list[str]]:
        """A check to call at each measurement (``reached``: the step's criterion holds): every
        :data:`RESEND_AFTER` s while the criterion does not hold, each group not in its mode of ``modes`` (the
        controller showing no sign of the target; ``None``: whatever its mode) is sent its target again by
        ``send(group)``. Returns the notes of the re-sends so far ("left_arm target sent again 2 times")."""
        sent_at = {group: self.link.now() for group in modes}
        resent = dict.fromkeys(modes, 0)

        def check(reached: bool) -> list[str]:
            current = self.link.modes()
            for group, mode in modes.items():
                if (not reached and (mode is None or current.get(group) != mode)
                        and self.link.now() - sent_at[group] >= RESEND_AFTER):
                    send(group)
                    sent_at[group] = self.link.now()
                    resent[group] += 1
            return [f"{group} target sent again {n} time{'s' if n > 1 else ''} (the controller showed no sign of "
                    "it)" for group, n in resent.items() if n]

        return check

    # --- steps --------------------------------------------------------------------------------------------

    def _hand_pose(self, q: np.ndarray, arm: str) -> pin.SE3:
        return self.robot.frame_pose(q, GRIPPER_FRAMES[arm])

    def _move_hands(self, step: MoveHands) -> None:
        q = self.link.configuration()
        frame = self.robot.frame_pose(q, step.frame)
        targets, sent = {}, {}
        goals = step.goals()
        for arm, goal in goals.items():
            in_frame = frame.actInv(self._hand_pose(q, arm))
            position = (np.asarray(goal.position) if goal.position is not None
                        else in_frame.translation + np.asarray(goal.offset))
            if goal.position_only:
                quaternion = np.zeros(4)  # the controller's "position only"
            elif goal.orientation is not None:
                quaternion = np.asarray(goal.orientation)
            else:
                quaternion = pin.Quaternion(in_frame.rotation).coeffs()  # coeffs(): x, y, z, w
            try:
                targets[arm] = pose_target(self.robot, q, arm, step.frame, position, quaternion)
            except CommandError as exc:
                raise StepFailed(str(exc)) from None
            sent[arm] = (step.frame, position, quaternion)
            if not step.plan:
                self.link.send_hand_target(arm, step.frame, position, quaternion)
        if step.move_base:  # the goals stay where they are in the world while the base moves under them
            base = planar_pose(*self.link.odometry()[0])
            targets = {arm: PoseTarget(arm, base @ in_base(self.robot, q, target), target.position_only, ODOM_FRAME)
                       for arm, target in targets.items()}
            sent = self._base_for_reach(targets)
        if step.plan:  # one planned move, answered as it starts: nothing to send again
            refusal = self.link.plan_hands(sent)
            if refusal:
                raise StepFailed(refusal)

            def resend(_reached: bool) -> list[str]:
                return []
        else:  # (an arm already tracking an earlier target shows no mode change: its target is sent again regardless)
            resend = self._resender(dict.fromkeys(sent), lambda arm: self.link.send_hand_target(arm, *sent[arm]))

        def measure() -> Measurement:
            q_now = self.link.configuration()
            base_now = planar_pose(*self.link.odometry()[0])
            position_error, orientation_error = 0.0, 0.0
            for arm, tracked in targets.items():  # in the frame the controller tracks it in, as it is now
                target = in_base(self.robot, q_now, tracked, base_now)
                pose = self._hand_pose(q_now, arm)
                position_error = max(position_error, float(np.linalg.norm(pose.translation - target[:3, 3])))
                if not goals[arm].position_only:
                    rotation = target[:3, :3].T @ pose.rotation
                    orientation_error = max(orientation_error, float(np.linalg.norm(pin.log3(rotation))))
            ok = position_error <= step.tolerance_m and orientation_error <= step.tolerance_rad
            resent = resend(ok)
            limits = [f"{arm} limited by {why}" for arm in targets if (why := self.link.hand_limitation(arm))]
            return Measurement(position_error, step.tolerance_m, "m", ok,
                               "; ".join([f"orientation {orientation_error:.4f} rad (tolerance {step.tolerance_rad:g})",
                                          *limits, *resent]))

        self._until(measure)

    def _base_for_reach(self, targets: dict[str, PoseTarget]) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
        """Where the planner finds ``targets`` (in ``odom``) out of the hands' reach from where the base stands,
        drive the base by the displacement it names (closed-loop on odometry, as a ``drive`` step's
        ``displacement``, and to rest), and ask again from there (at most :data:`BASE_REACH_DRIVES` drives); fail
        the step when they are reachable from nowhere it found. Returns the targets in ``base_link`` as it stands
        then, for ``plan_hands`` (whose planner answers for itself if they are still out of reach)."""
        for _drive in range(BASE_REACH_DRIVES):
            answer = self.link.check_reach(self._in_base_now(targets))
            if answer.reachable:
                break
            if answer.base_displacement is None:
                raise StepFailed(f"the planner: {answer.message}")
            x, y, yaw = answer.base_displacement
            self._notes.append(f"base moved by ({x:+.3f} m, {y:+.3f} m, {yaw:+.3f} rad) for the reach: "
                               f"{answer.message}")
            try:
                self._drive_displacement(Drive(displacement=[x, y, yaw]))
            finally:
                self.link.send_twist(np.zeros(3))
            self._stop_base()
        return self._in_base_now(targets)

    def _in_base_now(self, targets: dict[str, PoseTarget]) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
        """``targets`` (in ``odom``) as poses in ``base_link`` where the odometry has it now: (frame, position,
        quaternion x, y, z, w; all zeros for a position-only target)."""
        base = planar_pose(*self.link.odometry()[0])
        q = self.link.configuration()
        poses = {}
        for arm, target in targets.items():
            pose = in_base(self.robot, q, target, base)
            quaternion = np.zeros(4) if target.position_only else np.array(matrix_quaternion(pose[:3, :3]))
            poses[arm] = (BASE_FRAME, pose[:3, 3].copy(), quaternion)
        return poses

    def _move_joints(self, step: MoveJoints) -> None:
        targets = {group: np.asarray(values) for group, values in step.targets(self.config).items()}
        for group, values in targets.items():
            self.link.send_joint_target(group, values)
        resend = self._resender({group: "joint_move" for group in targets},
                                lambda group: self.link.send_joint_target(group, targets[group]))

        def measure() -> Measurement:
            error = max(float(np.max(np.abs(self.link.joint_positions(g) - v))) for g, v in targets.items())
            ok = error <= step.tolerance_rad
            return Measurement(error, step.tolerance_rad, "rad", ok, "; ".join(resend(ok)))

        self._until(measure)

    def _gripper(self, step: Gripper) -> None:
        strokes = step.strokes()
        for gripper, stroke in strokes.items():
            self.link.send_stroke(gripper, stroke)
        resend = self._resender(dict.fromkeys(strokes), lambda g: self.link.send_stroke(g, strokes[g]))

        def measure() -> Measurement:
            error = max(abs(self.link.stroke_mm(g) - s) for g, s in strokes.items())
            ok = error <= step.tolerance_mm
            return Measurement(error, step.tolerance_mm, "mm", ok, "; ".join(resend(ok)))

        self._until(measure)

    def _drive(self, step: Drive) -> None:
        try:
            if step.twist is not None:
                self._drive_twist(step)
            else:
                self._drive_displacement(step)
        finally:
            self.link.send_twist(np.zeros(3))
        self._stop_base()

    def _stop_base(self) -> None:
        """Send zero twists until the odometry shows the base stopped (how every drive that ran its course ends)."""
        while np.max(np.abs(self.link.odometry()[1])) > STOPPED_SPEED:
            self.link.send_twist(np.zeros(3))
            self._poll(None)

    def _drive_twist(self, step: Drive) -> None:
        twist = np.asarray(step.twist)
        samples: list[np.ndarray] = []

        def during(elapsed: float) -> None:
            self.link.send_twist(twist)
            if elapsed >= step.duration_s * 2.0 / 3.0:
                samples.append(self.link.odometry()[1])

        def measure() -> Measurement | None:
            if not samples:
                return None
            measured = np.median(samples, axis=0)  # a brief pause (a safety hold) does not move the median
            error = np.abs(measured - twist)
            value = float(max(np.hypot(error[0], error[1]), error[2]))
            return Measurement(value, step.tolerance_m_s, "m/s", value <= step.tolerance_m_s,
                               f"median measured twist {np.round(measured, 4).tolist()} over the last third "
                               f"(ω error in rad/s)")

        self._for(step.duration_s, measure, during)

    def _drive_displacement(self, step: Drive) -> None:
        start, _ = self.link.odometry()
        dx, dy, dyaw = step.displacement
        c, s = math.cos(start[2]), math.sin(start[2])
        goal = np.array([start[0] + c * dx - s * dy, start[1] + s * dx + c * dy, start[2] + dyaw])
        limit = self.config.chassis
        deceleration = min(limit.acceleration_x, limit.acceleration_y)

        def measure() -> Measurement:
            pose, twist = self.link.odometry()
            error = np.hypot(*(goal[:2] - pose[:2]))
            yaw_error = abs(_wrap(goal[2] - pose[2]))
            moving = np.max(np.abs(twist)) > STOPPED_SPEED
            ok = error <= step.tolerance_m and yaw_error <= step.tolerance_rad and not moving
            return Measurement(float(error), step.tolerance_m, "m", ok,
                               f"yaw {yaw_error:.4f} rad (tolerance {step.tolerance_rad:g})")

        while not (measurement := measure()).ok:
            self.link.send_twist(approach_twist(self.link.odometry()[0], goal, step.max_speed, step.max_omega,
                                                 deceleration, limit.acceleration_yaw))
            self._poll(measurement)
        self._last = measurement

    def _free_drive(self, step: FreeDrive) -> None:
        arm = f"{step.arm}_arm"
        start = self._hand_pose(self.link.configuration(), arm).translation
        refusal = self.link.set_free_drive(arm, True)
        if refusal:
            raise StepFailed(f"free-drive refused: {refusal}")
        self._wait_mode(arm, "free_drive")
        motion = [0.0]
        pushed = [step.push is None]

        def during(elapsed: float) -> None:
            if step.push is not None and not pushed[0] and elapsed >= step.push.start_s:
                pushed[0] = True
                if not self.link.push(GRIPPER_FRAMES[arm], np.asarray(step.push.force), step.push.duration_s):
                    self._notes.append("push skipped: no simulator on the graph")

        def measure() -> Measurement:
            moved = float(np.linalg.norm(self._hand_pose(self.link.configuration(), arm).translation - start))
            motion[0] = max(motion[0], moved)
            needed = step.min_motion_m if step.push is not None and not self._notes else 0.0
            return Measurement(motion[0], needed, "m", motion[0] >= needed, "largest hand motion from the start",
                               minimum=True)

        try:
            self._for(step.duration_s, measure, during)
        finally:
            refusal = self.link.set_free_drive(arm, False)
        if refusal:
            raise StepFailed(f"hold after free-drive refused: {refusal}")
        result = self._last
        self._wait_mode(arm, "hold")
        self._last = result

    def _hold(self, step: Hold) -> None:
        for arm in ARMS:
            refusal = self.link.set_free_drive(arm, False)
            if refusal:
                raise StepFailed(f"hold refused for {arm}: {refusal}")
        for arm in ARMS:
            self._wait_mode(arm, "hold")
        q = self.link.configuration()
        start = {arm: self._hand_pose(q, arm).translation for arm in ARMS}
        drift = [0.0]

        def measure() -> Measurement:
            q_now = self.link.configuration()
            now = max(float(np.linalg.norm(self._hand_pose(q_now, a).translation - start[a])) for a in ARMS)
            drift[0] = max(drift[0], now)
            return Measurement(drift[0], step.tolerance_m, "m", drift[0] <= step.tolerance_m, "largest hand drift")

        self._for(step.duration_s, measure)

    def _wait(self, step: Wait) -> None:
        self._for(step.duration_s, lambda: None)


def _wrap(angle: float) -> float:
    """``angle`` wrapped into (−π, π] (rad)."""
    return math.atan2(math.sin(angle), math.cos(angle))


def approach_twist(pose: np.ndarray, goal: np.ndarray, max_speed: float, max_omega: float, deceleration: float,
                    angular_deceleration: float) -> np.ndarray:
    """Body twist (vx, vy, ω) that drives ``pose`` (x, y, yaw) to ``goal``: speed = min(max, k·e, √(2·a·e)) along
    the error, so the base can stop at the goal within its deceleration ``a`` (m/s², rad/s²)."""
    error_world = goal[:2] - pose[:2]
    distance = float(np.hypot(*error_world))
    yaw_error = _wrap(goal[2] - pose[2])
    speed = min(max_speed, DISPLACEMENT_GAIN * distance, math.sqrt(2.0 * 0.5 * deceleration * distance))
    c, s = math.cos(pose[2]), math.sin(pose[2])
    direction = np.array([c * error_world[0] + s * error_world[1], -s * error_world[0] + c * error_world[1]])
    linear = direction / distance * speed if distance > 1e-9 else np.zeros(2)
    omega = math.copysign(min(max_omega, DISPLACEMENT_GAIN * abs(yaw_error),
                              math.sqrt(2.0 * 0.5 * angular_deceleration * abs(yaw_error))), yaw_error)
    return np.array([linear[0], linear[1], omega])


def format_measurement(measurement: Measurement | None) -> str:
    """``12.3 mm (tolerance 5 mm)`` style text of a measurement (m shown as mm)."""
    if measurement is None:
        return "no measurement"
    scale, unit = (1000.0, "mm") if measurement.unit == "m" else (1.0, measurement.unit)
    bound = "at least" if measurement.minimum else "tolerance"
    text = f"{measurement.value * scale:.2f} {unit} ({bound} {measurement.tolerance * scale:g} {unit})"
    return f"{text}, {measurement.detail}" if measurement.detail else text
