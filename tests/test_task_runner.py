"""The task runner (:class:`r1_wbc.tasks.runner.TaskRunner`) against an in-process fake robot, on a virtual clock.

:class:`FakeLink` implements the runner's ``RobotLink`` with a small model of a robot under the controller: joints
move toward their targets at a bounded speed (and settle at target + ``bias``, a sag the controller leaves), a hand
target moves the arm's joints by damped least squares on the real model's Jacobian, so the hand the runner measures
(forward kinematics of the joints it reads) really is where the joints put it; grippers ramp, the base's twist
follows the command within the chassis accelerations (``base_gain``: the share of the command it achieves) and
odometry integrates it; modes are the controller's; commands to a ``locked`` group are rejected with a time-stamped
reason, as the controller's status reports them. ``at(t, f)`` runs ``f`` when the virtual clock reaches ``t``.
Nothing sleeps in real time.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
import yaml

from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import ARMS, GRIPPER_FRAMES, MOTOR_GROUPS, RobotModel, planar_pose
from r1_wbc.tasks.report import LOOP_FIELDS, RunSeries, Series, loop_summary, run_figure, summary_table
from r1_wbc.tasks.runner import BASE_REACH_DRIVES, MODE_SWITCH_TIMEOUT, RESEND_AFTER, Reach, TaskRunner
from r1_wbc.tasks.schema import Task, TaskError, parse_task

DT = 0.01  # s, the fake's integration step
PERIOD = 0.05  # s, the runner's poll period


class FakeLink:
    """A robot under the controller, simulated in virtual time (see the module's docstring)."""

    def __init__(self, robot: RobotModel, config, joint_speed: float = 1.0, stroke_speed_mm_s: float = 100.0,
                 mode_delay: float | None = 0.2) -> None:
        self.robot, self.config = robot, config
        self.data = robot.model.createData()
        self.t = 0.0
        self.q = robot.configuration({g: np.asarray(config.ready_pose[g], float) for g in MOTOR_GROUPS})
        self.joint_speed = joint_speed  # rad/s, every joint
        self.bias = {g: np.zeros(len(config.ready_pose[g])) for g in MOTOR_GROUPS}  # where a joint move settles
        self.joint_goals: dict[str, np.ndarray] = {}
        self.hand_goals: dict[str, tuple[pin.SE3, bool]] = {}  # arm → (target in the world, position only)
        self.strokes = {"left_gripper": 0.0, "right_gripper": 0.0}
        self.stroke_goals = dict(self.strokes)
        self.stroke_speed = stroke_speed_mm_s
        self.stroke_stop = {"left_gripper": 0.0, "right_gripper": 0.0}  # an object between the fingers (mm)
        self.pose, self.twist, self.command = np.zeros(3), np.zeros(3), np.zeros(3)
        self.command_time = -math.inf
        self.base_gain = 1.0
        self.mode = {g: "hold" for g in MOTOR_GROUPS}
        self.mode_delay = mode_delay  # s until a requested free-drive/hold shows in the modes; None: never
        self.free_drive_refusal = ""
        self.simulator = True
        self.pushes: list[tuple[str, np.ndarray, float]] = []  # arm, force (N), until (s)
        self.damping = 20.0  # N·m·s/rad of a gravity-compensated arm in free-drive
        self.locked: dict[str, str] = {}  # group or "chassis" → why its commands are refused
        self.rejection = ""
        self.refused = 0
        self.limitation: dict[str, str] = {}
        self.events: list[tuple[float, callable]] = []
        self.twists: list[tuple[float, np.ndarray]] = []  # every twist sent (time, twist)
        self.free_drive_calls: list[tuple[str, bool]] = []
        self.plan_calls: list[dict] = []
        self.plan_refusal = ""
        # the planner's check_reach: its answers in turn, then reachable from where the base stands
        self.reach: list[Reach] = []
        self.reach_calls: list[tuple[np.ndarray, dict]] = []  # (base pose when asked, targets)
        self.hand_targets_sent = 0
        self.lost: dict[str, int] = {}  # group → how many of its next targets the transport loses (best-effort)

    # --- the world ----------------------------------------------------------------------------------------

    def at(self, t: float, action) -> None:
        self.events.append((t, action))

    def reject(self, reason: str) -> None:
        """The controller refuses a command: its status reports the reason, stamped (a new message each time)."""
        self.refused += 1
        self.rejection = f"{self.t:09.3f} {reason}"

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end - 1e-12:
            h = min(DT, end - self.t)
            self._step(h)
            self.t += h
            for event in [e for e in self.events if e[0] <= self.t]:
                self.events.remove(event)
                event[1]()

    def _step(self, h: float) -> None:
        for group, goal in list(self.joint_goals.items()):
            position = self.q[self.robot.q_index[group]]
            self.q[self.robot.q_index[group]] = position + np.clip(goal - position, -self.joint_speed * h,
                                                                   self.joint_speed * h)
            if np.array_equal(self.q[self.robot.q_index[group]], goal):
                del self.joint_goals[group]
                self.mode[group] = "hold"
        for arm, (target, position_only) in self.hand_goals.items():
            pose, jacobian = self._hand(arm, pin.LOCAL_WORLD_ALIGNED if position_only else pin.LOCAL)
            error = (target.translation - pose.translation if position_only
                     else pin.log6(pose.actInv(target)).vector)
            jacobian = jacobian[:3] if position_only else jacobian
            rate = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 1e-3 * np.eye(len(error)), 5.0 * error)
            self._move_arm(arm, np.clip(rate, -self.joint_speed, self.joint_speed) * h)
        for arm, force, until in self.pushes:
            if self.t < until and self.mode[arm] == "free_drive":
                _, jacobian = self._hand(arm, pin.LOCAL_WORLD_ALIGNED)
                self._move_arm(arm, jacobian[:3].T @ force / self.damping * h)
        for gripper, goal in self.stroke_goals.items():
            stroke = self.strokes[gripper]
            goal = max(goal, self.stroke_stop[gripper])
            self.strokes[gripper] = stroke + float(np.clip(goal - stroke, -self.stroke_speed * h,
                                                           self.stroke_speed * h))
        chassis = self.config.chassis
        wanted = self.base_gain * self.command if self.t - self.command_time <= chassis.command_timeout \
            else np.zeros(3)
        step = np.array([chassis.acceleration_x, chassis.acceleration_y, chassis.acceleration_yaw]) * h
        self.twist = self.twist + np.clip(wanted - self.twist, -step, step)
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        self.pose = self.pose + h * np.array([c * self.twist[0] - s * self.twist[1],
                                              s * self.twist[0] + c * self.twist[1], self.twist[2]])

    def _hand(self, arm: str, reference) -> tuple[pin.SE3, np.ndarray]:
        """The hand's pose in the world and its Jacobian over the arm's joints."""
        model, frame = self.robot.model, self.robot.model.getFrameId(GRIPPER_FRAMES[arm])
        pin.computeJointJacobians(model, self.data, self.q)
        pin.updateFramePlacements(model, self.data)
        jacobian = pin.getFrameJacobian(model, self.data, frame, reference)
        return self.data.oMf[frame].copy(), jacobian[:, self.robot.v_index[arm]]

    def _move_arm(self, arm: str, dq: np.ndarray) -> None:
        limits = self.config.group(arm)
        index = self.robot.q_index[arm]
        self.q[index] = np.clip(self.q[index] + dq, limits.position_lower, limits.position_upper)

    def _set_mode_later(self, arm: str, mode: str) -> None:
        if self.mode_delay is not None:
            self.at(self.t + self.mode_delay, lambda: self.mode.__setitem__(arm, mode))

    # --- RobotLink: measurements --------------------------------------------------------------------------

    def configuration(self) -> np.ndarray:
        return self.q.copy()

    def joint_positions(self, group: str) -> np.ndarray:
        return self.q[self.robot.q_index[group]].copy()

    def stroke_mm(self, gripper: str) -> float:
        return self.strokes[gripper]

    def odometry(self) -> tuple[np.ndarray, np.ndarray]:
        return self.pose.copy(), self.twist.copy()

    def modes(self) -> dict[str, str]:
        return dict(self.mode)

    def rejections(self) -> tuple[int, str]:
        return self.refused, self.rejection

    def hand_limitation(self, arm: str) -> str:
        return self.limitation.get(arm, "")

    # --- RobotLink: commands ------------------------------------------------------------------------------

    def _refused(self, group: str, what: str) -> bool:
        if group in self.locked:
            self.reject(f"{what} refused: {self.locked[group]}")
        elif self.mode.get(group) == "free_drive":
            self.reject(f"{group} is in free-drive: leave it before sending {what.split()[-1]}s")
        else:
            return False
        return True

    def _lose(self, group: str) -> bool:
        if self.lost.get(group):
            self.lost[group] -= 1
            return True
        return False

    def send_hand_target(self, arm, frame, position, quaternion_xyzw) -> None:
        self.hand_targets_sent += 1
        if self._lose(arm) or self._refused(arm, f"{arm} pose target"):
            return
        self._set_hand_goal(arm, frame, position, quaternion_xyzw)

    def plan_hands(self, targets) -> str:
        self.plan_calls.append(targets)
        if self.plan_refusal:
            return self.plan_refusal
        for arm, (frame, position, quaternion) in targets.items():
            self._set_hand_goal(arm, frame, position, quaternion)
        return ""

    def check_reach(self, targets) -> Reach:
        self.reach_calls.append((self.pose.copy(), targets))
        return self.reach.pop(0) if self.reach else Reach(True, "reached")

    def _set_hand_goal(self, arm, frame, position, quaternion_xyzw) -> None:
        position_only = not np.any(quaternion_xyzw)
        x, y, z, w = (0.0, 0.0, 0.0, 1.0) if position_only else quaternion_xyzw
        in_frame = pin.SE3(pin.Quaternion(w, x, y, z).toRotationMatrix(), np.asarray(position, float))
        pin.framesForwardKinematics(self.robot.model, self.data, self.q)
        self.hand_goals[arm] = (self.data.oMf[self.robot.model.getFrameId(frame)] * in_frame, position_only)
        self.joint_goals.pop(arm, None)
        self.mode[arm] = "ik"

    def send_joint_target(self, group, positions) -> None:
        if self._lose(group) or self._refused(group, f"{group} joint target"):
            return
        self.hand_goals.pop(group, None)
        self.joint_goals[group] = np.asarray(positions, float) + self.bias[group]
        self.mode[group] = "joint_move"

    def send_stroke(self, gripper, stroke_mm) -> None:
        if not self._lose(gripper) and not self._refused(gripper, f"{gripper} stroke"):
            self.stroke_goals[gripper] = float(stroke_mm)

    def send_twist(self, twist) -> None:
        self.twists.append((self.t, np.array(twist, float)))
        if "chassis" in self.locked:
            self.reject(f"chassis twist refused: {self.locked['chassis']}")
            self.command = np.zeros(3)
        else:
            self.command = np.array(twist, float)
        self.command_time = self.t

    def set_free_drive(self, arm, enabled) -> str:
        self.free_drive_calls.append((arm, enabled))
        if self.free_drive_refusal:
            return self.free_drive_refusal
        self.hand_goals.pop(arm, None)
        self.joint_goals.pop(arm, None)
        self._set_mode_later(arm, "free_drive" if enabled else "hold")
        return ""

    def push(self, link, force, duration) -> bool:
        if not self.simulator:
            return False
        arm = next(a for a in ARMS if GRIPPER_FRAMES[a] == link)
        self.pushes.append((arm, np.asarray(force, float), self.t + duration))
        return True


# --- fixtures and helpers -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture(scope="module")
def config(robot):
    return load_config(model=robot)


@pytest.fixture
def link(robot, config):
    return FakeLink(robot, config)


def task(text: str, config, robot) -> Task:
    """A task from the YAML text of a task file, validated as a user's file is."""
    return parse_task(yaml.safe_load(text), "<test>", config, robot)


class Run:
    """A runner over ``link`` that records every progress call (step index, elapsed s, measurement)."""

    def __init__(self, link: FakeLink, robot, config) -> None:
        self.polls: list[tuple[int, float, object]] = []
        self.runner = TaskRunner(link, robot, config, period=PERIOD,
                                 progress=lambda i, n, step, m, elapsed: self.polls.append((i, elapsed, m)))

    def __call__(self, task: Task):
        return self.runner.run(task)


def hand_position(robot, link, arm):
    return robot.frame_pose(link.configuration(), GRIPPER_FRAMES[arm]).translation


# --- move_joints --------------------------------------------------------------------------------------------

def test_move_joints_passes_once_within_tolerance_for_settle_s_and_reports_the_measured_error(link, robot, config):
    steps = task("""
name: bend
steps:
  - move_joints: {name: bend, torso: [0.6, -1.4, -1.0, 0.3], left_arm: [1.2, 2.5, -2.2, 0.3, 0.2, 0.1],
                  tolerance_rad: 0.01, settle_s: 0.5}
""", config, robot)
    link.bias["torso"] = np.array([0.0, 0.0, 0.006, 0.0])  # the torso settles 6 mrad off its target
    run = Run(link, robot, config)
    (result,) = run(steps)

    assert result.passed, result.message
    targets = steps.steps[0].targets(config)
    measured = max(float(np.max(np.abs(link.joint_positions(g) - np.asarray(v)))) for g, v in targets.items())
    assert result.measurement.value == pytest.approx(measured) and measured == pytest.approx(0.006)
    assert (result.measurement.unit, result.measurement.tolerance) == ("rad", 0.01)
    # It waited settle_s after the joints came within tolerance, and no longer than a poll beyond.
    within = next(elapsed for _, elapsed, m in run.polls if m is not None and m.ok)
    assert all(m.ok for _, elapsed, m in run.polls if elapsed >= within)
    assert within + 0.5 - 1e-9 <= result.duration_s <= within + 0.5 + PERIOD + 1e-9
    assert link.mode["torso"] == "hold" and link.mode["left_arm"] == "hold"


def test_targets_lost_on_the_way_are_sent_again_and_the_step_says_so(link, robot, config):
    """The controller's target subscriptions are best-effort: a lost joint target (the group never shows
    joint_move) and a lost hand target are sent again after RESEND_AFTER, and the steps pass with a note."""
    steps = task("""
name: lossy
steps:
  - move_joints: {name: bend, torso: [0.6, -1.4, -1.0, 0.3], timeout_s: 10}
  - move_hands: {name: reach, frame: base_link, left: {offset: [0.05, 0.0, 0.05]}, timeout_s: 10}
  - gripper: {name: open, left: 60, timeout_s: 10}
""", config, robot)
    link.lost = {"torso": 2, "left_arm": 1, "left_gripper": 1}
    joints, hands, gripper = Run(link, robot, config)(steps)
    assert joints.passed and hands.passed and gripper.passed, (joints.message, hands.message, gripper.message)
    assert "left_gripper target sent again" in gripper.measurement.detail
    assert "torso target sent again 2 times" in joints.measurement.detail
    # (a hand target is sent again each RESEND_AFTER until reached: an arm tracking an earlier one shows no sign)
    assert "left_arm target sent again" in hands.measurement.detail
    assert joints.duration_s >= 2 * RESEND_AFTER and link.lost == {"torso": 0, "left_arm": 0, "left_gripper": 0}


def test_a_target_the_controller_took_is_not_sent_again(link, robot, config):
    link.joint_speed = 0.05  # a joint move of several seconds: the group shows joint_move all along
    sent = []
    send = link.send_joint_target
    link.send_joint_target = lambda group, positions: (sent.append(group), send(group, positions))
    (result,) = Run(link, robot, config)(task("""
name: slow
steps:
  - move_joints: {name: bend, torso: [0.6, -1.4, -1.0, 0.3], timeout_s: 20}
""", config, robot))
    assert result.passed and result.duration_s > 3 * RESEND_AFTER, result.message
    assert sent == ["torso"] and "sent again" not in result.measurement.detail


# --- timeouts and stopping ----------------------------------------------------------------------------------

def test_a_criterion_never_met_times_out_and_the_run_stops_at_that_step(link, robot, config):
    steps = task("""
name: grasp
steps:
  - gripper: {name: open, left: 80}
  - gripper: {name: close on the cup, left: 0, timeout_s: 2}
  - wait: {name: admire, duration_s: 1}
""", config, robot)
    link.at(1.0, lambda: link.stroke_stop.__setitem__("left_gripper", 30.0))  # a cup, 30 mm wide, from t = 1 s
    results = Run(link, robot, config)(steps)

    assert [r.passed for r in results] == [True, False]  # the wait did not run
    failed = results[1]
    assert failed.label == "close on the cup" and failed.index == 2
    assert failed.message.startswith("timed out after 2 s: 30.00 mm (tolerance 2 mm)"), failed.message
    assert failed.duration_s == pytest.approx(2.0, abs=PERIOD + 1e-9)
    table = summary_table(results, [s.label for s in steps.steps], None, 500.0)
    assert "3  admire" in table and "not run" in table.split("admire")[1].splitlines()[0], table
    assert "step 2 (close on the cup): timed out after 2 s" in table, table
    assert table.endswith("controller loop: no status received"), table
    assert summary_table(results, [s.label for s in steps.steps], None, 500.0,
                         recorded=False).endswith("controller loop: not measured (--no-record)")


def test_the_run_figure_plots_the_ticks_compute_time_and_the_summary_reads_the_status_fields():
    """From status samples as r1_wbc_msgs/LoopStatus has them: the figure's last panel is the tick time in ms (it
    once plotted the rate, 200,000 "ms"), the summary's rate and late share come from the tick counters."""
    row = {"rate_hz": 199.5, "target_rate_hz": 200.0, "tick_p50": 0.0016, "tick_p99": 0.0094, "tick_max": 0.015,
           "gap_p99": 0.006, "gap_max": 0.015, "late_share": 0.01, "ticks": 0, "late_ticks": 0, "missed_deadlines": 0}
    samples = [(t, [row[name] if name not in ("ticks", "late_ticks") else {"ticks": 200, "late_ticks": 2}[name] * t
                    for name in LOOP_FIELDS]) for t in (0.0, 1.0, 2.0)]
    loop = Series.of(samples, 0.0)
    figure = run_figure(RunSeries({}, {}, Series(), Series(), loop, 0.005), "test")
    lines = {line.get_label(): line.get_ydata() for line in figure.axes[3].get_lines()}
    assert np.allclose(lines["tick p50"], 1.6) and np.allclose(lines["tick p99"], 9.4), lines
    assert np.allclose(lines["control period"], 5.0)
    report = loop_summary(loop)
    assert report.rate_hz == pytest.approx(200.0) and report.late_share == pytest.approx(0.01)
    assert report.tick_p50_s == pytest.approx(0.0016) and report.tick_p99_s == pytest.approx(0.0094)


# --- rejections ---------------------------------------------------------------------------------------------

def test_a_rejection_during_a_step_fails_it_with_the_controllers_reason(link, robot, config):
    steps = task("""
name: reject
steps:
  - move_joints: {name: left arm out, left_arm: [1.2, 2.5, -2.2, 0.3, 0.2, 0.1]}
  - move_joints: {name: never, pose: ready}
""", config, robot)
    link.locked["left_arm"] = "driver error on left_arm_joint3 (over-current)"
    results = Run(link, robot, config)(steps)

    assert len(results) == 1 and not results[0].passed
    assert results[0].message == f"the controller rejected a command: {link.rejections()[1]}"
    assert "left_arm joint target refused: driver error on left_arm_joint3 (over-current)" in results[0].message
    assert results[0].duration_s <= PERIOD + 1e-9  # at the first poll, not at the timeout


def test_a_rejection_from_before_the_step_does_not_fail_it(link, robot, config):
    link.locked["chassis"] = "safety hold"
    link.send_twist(np.array([0.1, 0.0, 0.0]))  # refused before the task: the status still shows it
    del link.locked["chassis"]
    (result,) = Run(link, robot, config)(task("name: g\nsteps: [{gripper: {left: 40}}]", config, robot))
    assert result.passed, result.message


def test_a_rejection_arriving_mid_step_fails_the_step(link, robot, config):
    link.at(0.3, lambda: link.reject("left_gripper stroke refused: e-stop pressed"))
    (result,) = Run(link, robot, config)(task("name: g\nsteps: [{gripper: {left: 100}}]", config, robot))
    assert not result.passed
    assert result.message.endswith("left_gripper stroke refused: e-stop pressed"), result.message
    assert 0.3 <= result.duration_s <= 0.3 + PERIOD + 1e-9


# --- drive --------------------------------------------------------------------------------------------------

DRIVE = """
name: drive
steps:
  - drive: {name: forward, twist: [0.3, 0.0, 0.0], duration_s: 3.0, tolerance_m_s: 0.02}
"""


def test_a_drive_step_is_judged_on_the_measured_twist(link, robot, config):
    link.base_gain = 0.95  # the base achieves 0.285 m/s of the 0.3 commanded: within 0.02
    (result,) = Run(link, robot, config)(task(DRIVE, config, robot))
    assert result.passed, result.message
    assert result.measurement.value == pytest.approx(0.015, abs=1e-6)
    assert "median measured twist [0.285, 0.0, 0.0]" in result.measurement.detail

    slow = FakeLink(robot, config)
    slow.base_gain = 0.9  # 0.27 m/s: 0.03 off
    (result,) = Run(slow, robot, config)(task(DRIVE, config, robot))
    assert not result.passed
    assert result.message.startswith("criterion not met: 0.03 m/s (tolerance 0.02 m/s)"), result.message
    assert np.allclose(slow.twists[-1][1], 0.0) and np.max(np.abs(slow.twist)) <= 0.01  # stopped either way


def test_a_drive_step_sends_a_zero_twist_when_it_ends_however_it_ends(link, robot, config):
    (result,) = Run(link, robot, config)(task(DRIVE, config, robot))
    assert result.passed, result.message
    assert np.allclose(link.twists[-1][1], 0.0) and np.max(np.abs(link.twist)) <= 0.01

    cut = FakeLink(robot, config)  # a timeout before the end of the drive
    (result,) = Run(cut, robot, config)(task(DRIVE.replace("tolerance_m_s: 0.02", "timeout_s: 1.0"), config,
                                             robot))
    assert not result.passed and result.message.startswith("timed out after 1 s"), result.message
    assert np.allclose(cut.twists[-1][1], 0.0), cut.twists[-3:]
    assert np.allclose(cut.twists[-2][1], [0.3, 0.0, 0.0])  # it was driving until then


def test_a_displacement_is_driven_closed_loop_on_odometry(link, robot, config):
    link.base_gain = 0.8  # a weak base: the loop on odometry still gets there
    link.pose = np.array([1.0, 2.0, math.pi / 2])
    (result,) = Run(link, robot, config)(task("""
name: d
steps:
  - drive: {displacement: [0.5, 0.0, 0.3], tolerance_m: 0.02, tolerance_rad: 0.03}
""", config, robot))
    assert result.passed, result.message
    assert np.hypot(link.pose[0] - 1.0, link.pose[1] - 2.5) <= 0.02  # 0.5 m forward = +y in the world
    assert abs(link.pose[2] - (math.pi / 2 + 0.3)) <= 0.03
    assert result.measurement.value == pytest.approx(np.hypot(link.pose[0] - 1.0, link.pose[1] - 2.5), abs=1e-3)
    assert np.allclose(link.twists[-1][1], 0.0)


def test_twists_refused_during_a_safety_pause_are_noted_not_failed(link, robot, config):
    link.at(0.5, lambda: link.locked.__setitem__("chassis", "safety hold: person in the protective field"))
    link.at(0.8, lambda: link.locked.pop("chassis"))
    (result,) = Run(link, robot, config)(task(DRIVE, config, robot))

    assert result.passed, result.message
    assert link.refused >= 5  # the pause really refused twists
    (note,) = result.notes
    assert note.startswith(f"{link.refused} twist(s) refused during safety pauses, the first: "), note
    assert note.endswith("chassis twist refused: safety hold: person in the protective field"), note

    # Refusals in any other step fail it.
    link.locked["left_gripper"] = "safety hold: person in the protective field"
    (result,) = Run(link, robot, config)(task("name: g\nsteps: [{gripper: {left: 50}}]", config, robot))
    assert not result.passed and "safety hold" in result.message


# --- gripper, wait, move_hands ------------------------------------------------------------------------------

def test_a_gripper_step_passes_when_the_stroke_settles_within_tolerance(link, robot, config):
    link.stroke_speed = 50.0
    run = Run(link, robot, config)
    (result,) = run(task("name: g\nsteps: [{gripper: {left: 30, right: 60, tolerance_mm: 1, settle_s: 0.2}}]",
                         config, robot))
    assert result.passed, result.message
    assert link.strokes == {"left_gripper": 30.0, "right_gripper": 60.0}
    # The right's 60 mm at 50 mm/s: within 1 mm after 1.18 s, then 0.2 s of settling.
    assert 1.18 + 0.2 - 1e-9 <= result.duration_s <= 1.18 + 0.2 + 2 * PERIOD
    assert (result.measurement.value, result.measurement.unit) == (0.0, "mm")


def test_a_wait_step_lasts_its_duration_in_virtual_time_and_passes(link, robot, config):
    (result,) = Run(link, robot, config)(task("name: w\nsteps: [{wait: {duration_s: 1.5}}]", config, robot))
    assert result.passed and result.measurement is None and result.message == ""
    assert 1.5 <= result.duration_s <= 1.5 + PERIOD + 1e-9 and link.now() == pytest.approx(result.duration_s)


def test_move_hands_is_measured_by_forward_kinematics_of_the_joints(link, robot, config):
    start = hand_position(robot, link, "left_arm")
    (result,) = Run(link, robot, config)(task("""
name: reach
steps:
  - move_hands: {frame: base_link, left: {offset: [0.05, 0.0, 0.05]}, tolerance_m: 0.003}
""", config, robot))
    assert result.passed, result.message
    reached = hand_position(robot, link, "left_arm")
    assert result.measurement.value == pytest.approx(np.linalg.norm(reached - (start + [0.05, 0.0, 0.05])))
    assert result.measurement.value <= 0.003 and link.mode["left_arm"] == "ik"


def test_an_unreachable_hand_target_times_out_naming_the_controllers_limitation(link, robot, config):
    link.limitation["left_arm"] = "reach (the target is 0.4 m beyond the arm)"
    (result,) = Run(link, robot, config)(task("""
name: reach
steps:
  - move_hands: {frame: base_link, left: {offset: [1.0, 0.0, 0.0]}, timeout_s: 3}
""", config, robot))
    assert not result.passed and result.message.startswith("timed out after 3 s: "), result.message
    assert "left_arm limited by reach (the target is 0.4 m beyond the arm)" in result.message


PLANNED = """
name: planned reach
steps:
  - move_hands: {frame: base_link, plan: true, left: {offset: [-0.05, 0.0, 0.05]}, right: {offset: [0.0, 0.0, 0.05]}}
"""


def test_a_planned_hand_step_asks_for_one_planned_move_and_is_measured_like_any(link, robot, config):
    start = {arm: hand_position(robot, link, arm) for arm in ("left_arm", "right_arm")}
    (result,) = Run(link, robot, config)(task(PLANNED, config, robot))
    assert result.passed, result.message
    assert len(link.plan_calls) == 1 and link.hand_targets_sent == 0
    (call,) = link.plan_calls
    assert sorted(call) == ["left_arm", "right_arm"] and call["left_arm"][0] == "base_link"
    np.testing.assert_allclose(call["left_arm"][1], start["left_arm"] + [-0.05, 0.0, 0.05], atol=1e-9)
    assert result.measurement.value <= 0.005


def test_a_planned_hand_step_the_planner_refuses_fails_with_its_answer(link, robot, config):
    link.plan_refusal = "plan hands: planner: left_arm unreachable by 120 mm; not moving"
    (result,) = Run(link, robot, config)(task(PLANNED, config, robot))
    assert not result.passed and result.message == link.plan_refusal
    assert link.hand_targets_sent == 0


MOVE_BASE = """
name: reach beyond
steps:
  - move_hands: {frame: base_link, plan: true, move_base: true, timeout_s: 60.0, left: {offset: [0.4, 0.0, 0.0]}}
"""


def world_hand(robot, link, arm) -> np.ndarray:
    """The hand's pose in the world (4×4): the fake base's pose composed with forward kinematics of the joints."""
    return planar_pose(*link.pose) @ robot.frame_pose(link.configuration(), GRIPPER_FRAMES[arm]).homogeneous


def test_a_planned_hand_step_with_move_base_drives_where_the_planner_says_then_plans_from_there(link, robot,
                                                                                                   config):
    """The goal 0.4 m ahead is out of reach: the planner names a displacement with a turn, the base drives it on
    odometry (a weak base: it takes the loop to get there) and stops, and the planned move is asked with the goal
    re-expressed in base_link where the base then stands, so the hand ends at the goal in the world."""
    link.base_gain = 0.8
    link.pose = np.array([1.0, 2.0, math.pi / 2])
    start = world_hand(robot, link, "left_arm")
    goal = start.copy()
    goal[:3, 3] += planar_pose(*link.pose)[:3, :3] @ [0.4, 0.0, 0.0]  # 0.4 m ahead of the base
    link.reach = [Reach(False, "left_arm unreachable by 250 mm", np.array([0.35, 0.05, 0.1]))]
    (result,) = Run(link, robot, config)(task(MOVE_BASE, config, robot))
    assert result.passed, result.message
    (asked_at, asked), (again_at, _) = link.reach_calls  # from the start, and from where the base stopped
    np.testing.assert_allclose(again_at, link.pose)
    np.testing.assert_allclose(asked_at, [1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(asked["left_arm"][1], robot.frame_pose(robot.configuration(
        {g: np.asarray(config.ready_pose[g], float) for g in MOTOR_GROUPS}), GRIPPER_FRAMES["left_arm"]).translation
        + [0.4, 0.0, 0.0], atol=1e-9)
    expected = planar_pose(1.0, 2.0, math.pi / 2) @ planar_pose(0.35, 0.05, 0.1)
    assert np.hypot(*(link.pose[:2] - expected[:2, 3])) <= 0.02  # the drive step's tolerances
    assert abs(link.pose[2] - (math.pi / 2 + 0.1)) <= 0.03
    assert np.allclose(link.twists[-1][1], 0.0) and np.max(np.abs(link.twist)) <= 0.01  # stopped
    ((frame, position, quaternion),) = link.plan_calls[0].values()
    in_base = np.linalg.inv(planar_pose(*link.pose)) @ goal  # the goal where the base stopped, not where it aimed
    assert frame == "base_link"
    np.testing.assert_allclose(position, in_base[:3, 3], atol=1e-9)
    rotation = pin.Quaternion(quaternion[3], *quaternion[:3]).toRotationMatrix()
    assert np.linalg.norm(pin.log3(in_base[:3, :3].T @ rotation)) <= 1e-9
    reached = world_hand(robot, link, "left_arm")
    assert np.linalg.norm(reached[:3, 3] - goal[:3, 3]) <= 0.005, (reached[:3, 3], goal[:3, 3])
    assert result.measurement.value == pytest.approx(np.linalg.norm(reached[:3, 3] - goal[:3, 3]), abs=1e-3)
    assert any("base moved by (+0.350 m, +0.050 m, +0.100 rad)" in note for note in result.notes), result.notes


def test_with_move_base_a_goal_reachable_from_where_the_base_stands_moves_no_base(link, robot, config):
    (result,) = Run(link, robot, config)(task(MOVE_BASE.replace("0.4", "0.05"), config, robot))
    assert result.passed, result.message
    assert len(link.reach_calls) == 1 and len(link.plan_calls) == 1
    assert not link.twists and np.allclose(link.pose, 0.0)


def test_with_move_base_a_goal_reachable_from_nowhere_fails_with_the_planners_answer_and_nothing_moves(link, robot,
                                                                                                        config):
    link.reach = [Reach(False, "left_arm unreachable by 900 mm; not with the base moved either")]
    (result,) = Run(link, robot, config)(task(MOVE_BASE, config, robot))
    assert not result.passed
    assert result.message == "the planner: left_arm unreachable by 900 mm; not with the base moved either"
    assert not link.twists and not link.plan_calls and link.hand_targets_sent == 0


def test_with_move_base_a_goal_left_just_beyond_reach_where_the_base_stopped_is_asked_for_again(link, robot, config):
    """The base stops within the drive's tolerances of the planner's displacement; asked again from there, the
    planner names a small correction, and after it the goal is reachable: two drives, one planned move. A planner
    that keeps naming displacements gets BASE_REACH_DRIVES of them, then plan_hands answers for itself."""
    link.reach = [Reach(False, "left_arm unreachable by 250 mm", np.array([0.35, 0.0, 0.0])),
                  Reach(False, "left_arm unreachable by 12 mm", np.array([0.02, 0.0, 0.0]))]
    (result,) = Run(link, robot, config)(task(MOVE_BASE, config, robot))
    assert result.passed, result.message
    assert len(link.reach_calls) == 3 and len(link.plan_calls) == 1
    assert sum("base moved by" in note for note in result.notes) == 2, result.notes
    assert np.hypot(*link.pose[:2]) == pytest.approx(0.37, abs=0.03)

    stubborn = FakeLink(robot, config)
    stubborn.reach = [Reach(False, "left_arm unreachable by 12 mm", np.array([0.02, 0.0, 0.0]))] * 5
    (result,) = Run(stubborn, robot, config)(task(MOVE_BASE, config, robot))
    assert len(stubborn.reach_calls) == BASE_REACH_DRIVES and len(stubborn.plan_calls) == 1


def test_move_base_without_plan_is_refused_when_the_file_loads(robot, config):
    with pytest.raises(TaskError, match="move_base: true needs plan: true"):
        task(MOVE_BASE.replace("plan: true, ", ""), config, robot)


# --- free_drive ---------------------------------------------------------------------------------------------

FREE_DRIVE = """
name: guide
steps:
  - free_drive:
      arm: left
      duration_s: 3.0
      push: {force: [5.0, 0.0, 0.0], duration_s: 0.5, start_s: 1.0}
  - wait: {name: after, duration_s: 0.5}
"""


def test_a_free_drive_step_awaits_the_mode_and_measures_the_hand_motion(link, robot, config):
    link.mode_delay = 0.5
    run = Run(link, robot, config)
    start = hand_position(robot, link, "left_arm")
    results = run(task(FREE_DRIVE, config, robot))

    assert [r.passed for r in results] == [True, True], results[0].message
    free = results[0]
    moved = float(np.linalg.norm(hand_position(robot, link, "left_arm") - start))
    assert free.measurement.value == pytest.approx(moved) and moved >= 0.03 and free.measurement.minimum
    assert link.free_drive_calls == [("left_arm", True), ("left_arm", False)]
    assert link.mode["left_arm"] == "hold"
    # The duration counts from the mode switch: 0.5 s to switch, 3 s in free-drive, 0.5 s to hold again.
    assert 0.5 + 3.0 + 0.5 - 1e-9 <= free.duration_s <= 0.5 + 3.0 + 0.5 + 4 * PERIOD


def test_free_drive_without_a_simulator_skips_the_push_with_a_note(link, robot, config):
    link.simulator = False
    (free, _) = Run(link, robot, config)(task(FREE_DRIVE, config, robot))
    assert free.passed and free.notes == ["push skipped: no simulator on the graph"]


def test_a_refused_free_drive_fails_the_step_with_the_links_message(link, robot, config):
    link.free_drive_refusal = "/r1_wbc/free_drive_left is not available"
    results = Run(link, robot, config)(task(FREE_DRIVE, config, robot))
    assert len(results) == 1 and not results[0].passed
    assert results[0].message == "free-drive refused: /r1_wbc/free_drive_left is not available"


def test_a_mode_that_never_switches_fails_the_free_drive_step(link, robot, config):
    link.mode_delay = None  # the controller accepts, but never reports free_drive
    (result,) = Run(link, robot, config)(task(FREE_DRIVE, config, robot))
    assert not result.passed
    assert result.message == (f"left_arm did not report mode free_drive within {MODE_SWITCH_TIMEOUT:g} s "
                              f"(it reports hold)")
    assert result.duration_s == pytest.approx(MODE_SWITCH_TIMEOUT, abs=PERIOD + 1e-9)
