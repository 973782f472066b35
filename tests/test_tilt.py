"""The feedforward on a tilted floor: gravity's direction from the chassis IMU (rig: the plant's floor tilted), and
what happens when the IMU goes silent or reads nonsense. The plant's gravity is its own (``R_wbᵀ·g`` from its base
orientation, r1_wbc.sim.plant); the controller only sees the IMU's orientation."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from rclpy.serialization import serialize_message
from rig import ROBOT, Rig
from sensor_msgs.msg import Imu

from r1_wbc.control.state import ImuReading
from r1_wbc.robot.config import load_config
from r1_wbc.robot.model import MOTOR_GROUPS
from r1_wbc.ros import codec
from r1_wbc.sim.config import load_sim_config

PITCH = 0.15  # rad (8.6°): a ramp
TILTED = load_sim_config().model_copy(update={"floor_tilt": (0.05, PITCH)})


def tilt_config(**tilt):
    return load_config(model=ROBOT, overrides={"tilt": tilt})


def holding_error(config) -> float:
    """The largest joint error (rad) after 2 s of holding the start pose on the tilted floor."""
    rig = Rig(config, sim_config=TILTED)
    start = {g: rig.plant.joint_feedback(g, rig.now).position.copy() for g in MOTOR_GROUPS}
    rig.tick(400)
    return max(float(np.abs(rig.plant.joint_feedback(g, rig.now).position - start[g]).max()) for g in MOTOR_GROUPS)


def test_on_a_tilted_floor_the_imu_feedforward_holds_the_pose():
    with_imu = holding_error(tilt_config(source="imu_chassis"))
    upright = holding_error(tilt_config(source="upright"))
    assert with_imu < 2e-3, f"with the IMU the pose sagged {with_imu * 1e3:.2f} mrad on an {PITCH} rad ramp"
    assert upright > 3 * with_imu and upright > 5e-3, (
        f"taken upright the pose sagged only {upright * 1e3:.2f} mrad (IMU: {with_imu * 1e3:.2f}): the test shows "
        "nothing")


def _give_up_the_imu(filter_time: float) -> float:
    """On the tilted floor, the IMU goes silent: the largest per-tick change of t_ff (Nm) through the switch to an
    upright base, which must happen with a warning and end at the upright gravity."""
    config = tilt_config(filter_time=filter_time)
    rig = Rig(config, sim_config=TILTED)
    rig.tick(100)
    assert "feedforward from the chassis IMU" in " ".join(rig.event_texts())
    since = len(rig.sent["torso"])
    rig.silent.add("imu")
    rig.tick(round((config.safety.feedback_lost_timeout + 1.0) / rig.period))
    assert any("upright (the chassis IMU silent)" in text for text in rig.event_texts()), rig.event_texts()[-5:]
    np.testing.assert_allclose(rig.controller.gravity_direction.vector, [0.0, 0.0, -9.81], atol=1e-3)
    assert not rig.violations
    return max(float(np.abs(np.diff([c.t_ff for c in rig.sent[g][since:]], axis=0)).max()) for g in MOTOR_GROUPS)


def test_a_silent_imu_turns_the_feedforward_upright_without_a_jump():
    filtered, unfiltered = _give_up_the_imu(load_config().tilt.filter_time), _give_up_the_imu(0.0)
    assert unfiltered > 5.0, f"unfiltered, the switch stepped t_ff only {unfiltered:.2f} Nm: the test shows nothing"
    assert filtered < 0.1 * unfiltered, (f"t_ff stepped {filtered:.2f} Nm in one tick when the IMU was given up "
                                         f"({unfiltered:.2f} Nm unfiltered)")


def test_an_imu_beyond_the_tilt_limit_is_not_believed():
    rig = Rig(tilt_config(max_tilt=0.3), sim_config=TILTED)
    rig.silent.add("imu")
    rig.state.imu = ImuReading(pin.rpy.rpyToMatrix(0.0, 0.5, 0.0), rig.now)  # 29°: a fault, or a falling robot
    rig.tick()
    rig.state.imu = ImuReading(pin.rpy.rpyToMatrix(0.0, 0.5, 0.0), rig.now)
    rig.tick(40)
    texts = " ".join(rig.event_texts())
    assert "beyond tilt.max_tilt" in texts and "28.6°" in texts, texts
    np.testing.assert_allclose(rig.controller.gravity_direction.vector, [0.0, 0.0, -9.81], atol=1e-9)


def test_the_imu_mounting_is_taken_out():
    """An IMU mounted rolled by 0.2 rad on a level base reads a roll of 0.2 rad: with ``imu_rpy`` saying so, the
    base is level."""
    rig = Rig(tilt_config(imu_rpy=[0.2, 0.0, 0.0], filter_time=0.0))
    rig.silent.add("imu")
    rig.state.imu = ImuReading(pin.rpy.rpyToMatrix(0.2, 0.0, 0.0), rig.now)
    rig.tick()
    np.testing.assert_allclose(rig.controller.gravity_direction.vector, [0.0, 0.0, -9.81], atol=1e-9)


@pytest.mark.parametrize("frame", ["", "imu", "imu_chassis_link", "abcdefg"])
def test_the_raw_imu_orientation_matches_rclpy(frame):
    rotation = pin.rpy.rpyToMatrix(0.1, -0.2, 2.5)
    q = pin.Quaternion(rotation)
    msg = Imu()
    msg.header.frame_id = frame
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q.x, q.y, q.z, q.w
    msg.angular_velocity.x = 7.0  # fields after the orientation do not leak in
    np.testing.assert_allclose(codec.decode_imu_orientation(serialize_message(msg)), rotation, atol=1e-12)


def test_a_zero_or_non_finite_quaternion_is_refused():
    msg = Imu()
    msg.orientation.w = 0.0
    with pytest.raises(codec.CodecError, match="not a unit quaternion"):
        codec.decode_imu_orientation(serialize_message(msg), "/hdas/imu_chassis")
    msg.orientation.w, msg.orientation.x = 1.0, math.nan
    with pytest.raises(codec.CodecError, match="/hdas/imu_chassis"):
        codec.decode_imu_orientation(serialize_message(msg), "/hdas/imu_chassis")
