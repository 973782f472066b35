"""Task files: every shipped file loads; malformed ones are refused with the file, the step and the key."""

from __future__ import annotations

import pytest
import yaml

from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import RobotModel
from r1_wbc.tasks.runner import approach_twist
from r1_wbc.tasks.schema import TASKS_DIR, Drive, FreeDrive, MoveHands, MoveJoints, TaskError, load_task


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture(scope="module")
def config(robot):
    return load_config(model=robot)


@pytest.mark.parametrize("path", sorted(TASKS_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_task_file_loads(path, config, robot):
    task = load_task(path, config, robot)
    assert task.name and task.steps


def test_the_demo_visits_every_capability(config, robot):
    kinds = {step.kind for step in load_task(TASKS_DIR / "demo.yaml", config, robot).steps}
    assert {"move_hands", "move_joints", "gripper", "drive", "free_drive", "hold"} <= kinds


def test_steps_parse_into_their_types(tmp_path, config, robot):
    path = tmp_path / "ok.yaml"
    path.write_text(yaml.safe_dump({"name": "ok", "steps": [
        {"move_hands": {"frame": "base_link", "left": {"offset": [0.1, 0, 0]}, "tolerance_m": 0.004}},
        {"move_joints": {"pose": "ready"}},
        {"drive": {"displacement": [0.5, 0.0, 0.2]}},
        {"free_drive": {"arm": "right", "duration_s": 4, "push": {"force": [0, 0, 10]}}},
        {"wait": {"duration_s": 1.5, "timeout_s": 3}},
    ]}))
    task = load_task(path, config, robot)
    hands, joints, drive, free_drive, wait = task.steps
    assert isinstance(hands, MoveHands) and list(hands.goals()) == ["left_arm"] and hands.tolerance_m == 0.004
    assert isinstance(joints, MoveJoints) and joints.targets(config)["torso"] == list(config.ready_pose["torso"])
    assert isinstance(drive, Drive) and drive.deadline == 20.0
    assert isinstance(free_drive, FreeDrive) and free_drive.deadline == 24.0
    assert wait.deadline == 3.0 and wait.label == "wait"


def _write(tmp_path, steps, **top):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"name": "bad", "steps": steps, **top}))
    return path


@pytest.mark.parametrize("steps, expected", [
    ([{"jump": {}}], "step 1: unknown step kind 'jump' (allowed: move_hands"),
    ([{"wait": {"duration_s": 1}, "hold": {"duration_s": 1}}], "step 1: a step is a mapping with exactly one key"),
    ([{"wait": {"duration_s": 1}}, {"move_hands": {"left": {"offset": [0, 0]}}}],
     "step 2 (move_hands): left.offset: List should have at least 3 items"),
    ([{"move_hands": {"left": {"offset": [0, 0, 0], "position": [0, 0, 0]}}}],
     "step 1 (move_hands): left: give exactly one of position [x, y, z] or offset"),
    ([{"move_hands": {"left": {"offset": [0, 0, 0], "orientation": [0, 0, 0, 0.5]}}}],
     "step 1 (move_hands): left: orientation [x, y, z, w] must be a unit quaternion"),
    ([{"move_hands": {"frame": "moon", "right": {"offset": [0, 0, 0.1]}}}],
     "step 1 (move_hands): frame: unknown frame 'moon'"),
    ([{"move_hands": {"tolerance_m": 0.005}}], "step 1 (move_hands): give a goal for left, right or both"),
    ([{"move_joints": {"left_arm": [0, 0, 0, 0, 0, 5.0]}}],
     "step 1 (move_joints): left_arm[5] = 5.0: allowed range"),
    ([{"move_joints": {"torso": [0, 0, 0]}}], "step 1 (move_joints): torso needs 4 positions"),
    ([{"move_joints": {"pose": "sitting"}}], "step 1 (move_joints): pose: Input should be 'ready'"),
    ([{"gripper": {"left": 150}}], "step 1 (gripper): left: Input should be less than or equal to 100"),
    ([{"drive": {"twist": [2.0, 0, 0], "duration_s": 1}}],
     "step 1 (drive): twist: linear speed 2 m/s beyond chassis.max_linear_speed = 1.5 m/s"),
    ([{"drive": {"twist": [0.1, 0, 0]}}], "step 1 (drive): a twist [vx m/s, vy m/s, omega rad/s] needs"),
    ([{"drive": {"displacement": [0.1, 0, float("nan")]}}],
     "step 1 (drive): displacement[2]: Input should be a finite"),
    ([{"free_drive": {"arm": "middle", "duration_s": 2}}], "step 1 (free_drive): arm: Input should be 'left' or"),
    ([{"free_drive": {"arm": "left", "duration_s": 2, "push": {"force": [0, 0, 5], "start_s": 1.5}}}],
     "step 1 (free_drive): the push (start_s + duration_s = 2.5 s) must end within duration_s = 2 s"),
    ([{"hold": {"duration_s": 2, "tolerance": 0.01}}], "step 1 (hold): tolerance: Extra inputs are not permitted"),
    ([{"hold": {}}], "step 1 (hold): duration_s: Field required"),
    ([{"wait": {"duration_s": 1, "timeout_s": -1}}], "step 1 (wait): timeout_s: Input should be greater than 0"),
    ([{"wait": 3}], "step 1 (wait): the parameters must be a mapping of keys to values, got 3"),
])
def test_malformed_steps_are_refused_naming_file_step_and_key(tmp_path, config, robot, steps, expected):
    path = _write(tmp_path, steps)
    with pytest.raises(TaskError) as error:
        load_task(path, config, robot)
    assert str(error.value).startswith(f"{path}: "), str(error.value)
    assert expected in str(error.value), str(error.value)


@pytest.mark.parametrize("content, expected", [
    ("name: x\nsteps: [", "not valid YAML"),
    ("- wait: {duration_s: 1}\n", "the top level must be a mapping with name, description and steps"),
    ("name: x\nsteps: []\n", "steps: a non-empty list of steps is required"),
    ("steps: [{wait: {duration_s: 1}}]\n", "name: a non-empty string is required"),
    ("name: x\nstep: [{wait: {duration_s: 1}}]\n", "unknown key(s) step"),
])
def test_malformed_files_are_refused(tmp_path, config, robot, content, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    with pytest.raises(TaskError, match=str(path)) as error:
        load_task(path, config, robot)
    assert expected in str(error.value)


def test_a_missing_file_names_the_file(tmp_path, config, robot):
    with pytest.raises(TaskError, match="nothere.yaml: cannot read"):
        load_task(tmp_path / "nothere.yaml", config, robot)


def test_the_approach_twist_points_at_the_goal_and_slows_near_it():
    """Body twist toward a goal: along the error in the body frame, capped, and smaller close to the goal."""
    import numpy as np

    far = approach_twist(np.array([0.0, 0.0, np.pi / 2]), np.array([1.0, 0.0, np.pi / 2]), 0.3, 0.5, 1.0, 1.0)
    assert far[0] == pytest.approx(0.0, abs=1e-9) and far[1] == pytest.approx(-0.3)  # goal on the robot's right
    near = approach_twist(np.zeros(3), np.array([0.01, 0.0, 0.0]), 0.3, 0.5, 1.0, 1.0)
    assert 0.0 < near[0] < 0.1 and near[2] == 0.0
    turn = approach_twist(np.zeros(3), np.array([0.0, 0.0, -1.0]), 0.3, 0.5, 1.0, 1.0)
    assert turn[2] == pytest.approx(-0.5) and not turn[:2].any()
