"""Hold and free-drive over real ROS 2: the simulated R1 and the controller run as separate processes."""

from __future__ import annotations

import time

import numpy as np
from harness import Stack, assert_commands_within_limits
from std_srvs.srv import SetBool

from r1_wbc.robot.config import load_config
from r1_wbc.sim.config import load_sim_config

READY = load_sim_config().initial_pose


def test_hold_keeps_the_start_pose(tmp_path):
    with Stack(tmp_path) as stack:
        stack.wait_for_commands()
        start_hands = {arm: None for arm in ("left_arm", "right_arm")}
        for arm in start_hands:
            start_hands[arm] = stack.robot.frame_pose(stack.robot.configuration(READY),
                                                      f"{arm.split('_')[0]}_gripper_link").translation
        time.sleep(10.0)
        for group, pose in READY.items():
            error = np.abs(stack.positions(group) - pose).max()
            assert error < 2e-3, f"{group} drifted {error * 1e3:.2f} mrad from its start pose"
        for arm, start in start_hands.items():
            drift = np.linalg.norm(stack.hand_position(arm) - start)
            assert drift < 1e-3, f"{arm} gripper link moved {drift * 1e3:.2f} mm"
        # The first command continues the stand: p_des is the start pose and t_ff carries gravity.
        for group, pose in READY.items():
            first_p_des = stack.command_arrays(group, "p_des")[0]
            np.testing.assert_allclose(first_p_des, pose, atol=1e-4)
        assert_commands_within_limits(stack, load_config())


def _free_drive(stack: Stack, arm: str, enabled: bool) -> None:
    side = arm.split("_")[0]
    response = stack.call(SetBool, f"/r1_wbc/free_drive_{side}", SetBool.Request(data=enabled))
    assert response.success, response.message


def test_free_drive_floats_follows_a_push_and_stays(tmp_path):
    with Stack(tmp_path) as stack:
        stack.wait_for_commands()
        # Half a second of holding first, so that the switch into free-drive has commands before it to compare with.
        first_command = stack.commands["left_arm"][0][0]
        stack.wait_until(lambda: time.monotonic() - first_command > 0.5, 5.0, "half a second of hold commands")
        torso_start = stack.positions("torso").copy()
        right_start = stack.hand_position("right_arm")
        _free_drive(stack, "left_arm", True)
        start = stack.hand_position("left_arm")
        time.sleep(10.0)
        drift = np.linalg.norm(stack.hand_position("left_arm") - start)
        assert drift < 5e-3, f"left hand drifted {drift * 1e3:.2f} mm in 10 s of free-drive"

        before_push = stack.hand_position("left_arm")
        stack.push("left_gripper_link", (0.0, 20.0, 0.0), duration=1.0)
        time.sleep(2.0)  # the 1 s push, then the arm settles under its free-drive damping
        moved = np.linalg.norm(stack.hand_position("left_arm") - before_push)
        assert moved > 0.05, f"a 20 N push for 1 s moved the hand only {moved * 1e3:.1f} mm"
        left_at = stack.hand_position("left_arm")
        time.sleep(5.0)
        stayed = np.linalg.norm(stack.hand_position("left_arm") - left_at)
        assert stayed < 5e-3, f"after the push the hand moved {stayed * 1e3:.2f} mm in 5 s"

        # The torso and the other arm held while the left arm was pushed around.
        torso_error = np.abs(stack.positions("torso") - torso_start).max()
        assert torso_error < 2e-3, f"torso moved {torso_error * 1e3:.2f} mrad under the moving arm"
        right_drift = np.linalg.norm(stack.hand_position("right_arm") - right_start)
        assert right_drift < 1e-3, f"the holding right hand moved {right_drift * 1e3:.2f} mm"

        # Leaving free-drive re-holds where the arm is, with no jump in p_des or t_ff.
        _free_drive(stack, "left_arm", False)
        time.sleep(1.0)
        held = np.linalg.norm(stack.hand_position("left_arm") - left_at)
        assert held < 5e-3, f"re-hold moved the hand {held * 1e3:.2f} mm"
        p_des = stack.command_arrays("left_arm", "p_des")
        t_ff = stack.command_arrays("left_arm", "t_ff")
        kp = stack.command_arrays("left_arm", "kp")
        # The mode switches, found in the commands themselves: free-drive is the only mode that sends kp = 0.
        free = np.all(kp == 0.0, axis=1)
        switched = int(np.argmax(free))
        back = switched + int(np.argmax(~free[switched:]))
        assert switched >= 5 and free[switched] and not free[back], \
            "no hold before free-drive, no free-drive commands, or free-drive never ended"
        assert np.all(free[switched:back]) and not np.any(free[back:]), "kp left 0 during free-drive"
        for index in (switched, back):
            window = slice(index - 5, index + 5)
            assert np.abs(np.diff(p_des[window], axis=0)).max() < 5e-3, "p_des jumped at a mode switch"
            assert np.abs(np.diff(t_ff[window], axis=0)).max() < 0.2, "t_ff jumped at a mode switch"
        assert_commands_within_limits(stack, load_config())


def test_free_drive_without_feedforward_lets_the_arm_fall(tmp_path):
    with Stack(tmp_path, config_overrides={"gravity_feedforward": False}) as stack:
        stack.wait_for_commands()
        start = stack.hand_position("left_arm")
        _free_drive(stack, "left_arm", True)
        time.sleep(3.0)
        fall = start[2] - stack.hand_position("left_arm")[2]
        assert fall > 0.05, f"with no feedforward the free-driven hand fell only {fall * 1e3:.1f} mm"


def test_controller_waits_for_feedback_and_refuses_modes_until_then(tmp_path):
    with Stack(tmp_path, sim=False) as stack:
        stack.wait_until(lambda: "waiting for feedback from: torso, left_arm" in stack.log("controller"), 20.0,
                         "the controller's wait log")
        response = stack.call(SetBool, "/r1_wbc/free_drive_left", SetBool.Request(data=True))
        assert not response.success and "waiting for driver feedback" in response.message
        assert not any(stack.commands.values()), "the controller commanded before any feedback"
        stack.start_sim()
        stack.wait_for_commands()
        assert "holding the measured pose" in stack.log("controller")


def test_hand_payload_is_settable_while_running(tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    def set_parameters(**values):
        parameters = []
        for name, value in values.items():
            if isinstance(value, list):
                parameter_value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
            else:
                parameter_value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
            parameters.append(Parameter(name=name, value=parameter_value))
        return stack.call(SetParameters, "/r1_wbc/set_parameters", SetParameters.Request(parameters=parameters)).results

    # The gripper link's own centre of mass: where the sim's external force acts.
    gripper_com = [-0.031107, 0.0, 0.0]
    with Stack(tmp_path) as stack:
        stack.wait_for_commands()
        before = stack.command_arrays("left_arm", "t_ff")[-1]
        # While holding (the gains ride out the moment between the two), declare the payload and let the sim
        # carry the same 2 kg: its weight pushes the gripper link down from now on.
        results = set_parameters(payload_left_mass=2.0, payload_left_com=gripper_com)
        assert all(r.successful for r in results), [r.reason for r in results]
        stack.push("left_gripper_link", (0.0, 0.0, -2.0 * 9.81), duration=30.0)
        time.sleep(1.0)
        after = stack.command_arrays("left_arm", "t_ff")[-1]
        assert np.abs(after - before).max() > 0.5, "a 2 kg payload did not change the arm's feedforward"
        # Floating in free-drive with the payload: the feedforward carries it, the hand does not sink.
        _free_drive(stack, "left_arm", True)
        time.sleep(0.5)
        start = stack.hand_position("left_arm")
        time.sleep(3.0)
        sink = np.linalg.norm(stack.hand_position("left_arm") - start)
        assert sink < 5e-3, f"the hand with its declared payload moved {sink * 1e3:.2f} mm in free-drive"
        refused = set_parameters(payload_left_mass=9.0)[0]
        assert not refused.successful and "outside [0, 5] kg" in refused.reason
