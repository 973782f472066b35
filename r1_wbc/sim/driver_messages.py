"""The simulated driver's messages: the commands it takes and the feedback it publishes, in the layouts of the
driver document (``INTERFACE.md`` section 1, ``seed/galaxea_r1_driver_interface.zh.txt``).

Decoders turn a received command into a :mod:`r1_wbc.sim.driver_values` value or raise :class:`CommandRejected`
with the reason (wrong lengths, non-finite values, a stroke outside 0–100 mm); the node logs it and changes nothing.
Encoders build each feedback message from the plant's readings; every stamp is given in seconds of the driver's
clock.

Commands (driver in):
- ``control_arm_*``: MotorControl, hybrid mode, ``p_des, v_des, kp, kd, t_ff`` one entry per joint J1..J6, or 7
  with the gripper joint last (not simulated: dropped); ``control_torso``: the same for J1..J4. All five arrays
  have the length of ``p_des``: the servo-mode layout (no kp, kd) is not simulated and is rejected.
- ``control_chassis``: MotorControl, ``p_des`` = steering angles [fl, fr, rear] (rad), ``v_des`` = linear wheel
  speeds (m/s); kp, kd, t_ff unused (not read).
- ``position_control_gripper_*``: Float32, the stroke (mm, 0–100).

Feedback (driver out): JointState for the arms (``[J1..J6, gripper joint]``, 7 entries in each field), the torso
(``[J1..J4]``), the chassis (position: 3 steering angles; velocity: 3 linear wheel speeds and 3 zeros; effort: 6
zeros) and the grippers (position ``[stroke_mm]``, velocity and effort empty: "unused"); FeedbackStatus with one
entry per joint in error; Imu; Bms; ControllerSignalStamped (``mode`` 2: chassis on the remote, 5: on the host).
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping

import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, TransformStamped
from hdas_msg.msg import Bms, ControllerSignalStamped, FeedbackStatus, FeedbackStatusDetail, MotorControl
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float32
from tf2_msgs.msg import TFMessage

from r1_wbc.robot.driver_errors import DRIVER_ERRORS
from r1_wbc.sim.driver_values import JointReadings, ModuleReadings, ModuleTargets, MotorTarget

MODE_REMOTE = 2  # ControllerSignal.mode: the chassis follows the remote controller
MODE_HOST = 5    # ... follows the host computer's commands
MODULES = 3
CHASSIS_FIELD_SIZE = 6  # chassis velocity and effort: [v_fl, v_fr, v_rear, 0, 0, 0], [0] * 6
STROKE_MM = (0.0, 100.0)
HYBRID_FIELDS = ("p_des", "v_des", "kp", "kd", "t_ff")
STANDARD_GRAVITY = 9.81  # m/s²


class CommandRejected(ValueError):
    """A received command does not have the driver's layout or holds a value the driver cannot take."""


# --- commands in ------------------------------------------------------------------------------------------

def _finite(values, what: str) -> np.ndarray:
    array_ = np.asarray(values, dtype=float)
    if not np.isfinite(array_).all():
        bad = np.flatnonzero(~np.isfinite(array_))
        raise CommandRejected(f"{what} holds non-finite values at {bad.tolist()}: {array_.tolist()}")
    return array_


def decode_motor_control(msg: MotorControl, joints: int, topic: str, gripper_joint: bool = False) -> MotorTarget:
    """A hybrid-mode command for a group of ``joints`` motors; with ``gripper_joint`` a ``joints + 1``-th entry
    (the gripper joint, an arm's 7th) is accepted and dropped."""
    sizes = {key: len(getattr(msg, key)) for key in HYBRID_FIELDS}
    allowed = (joints, joints + 1) if gripper_joint else (joints,)
    if sizes["p_des"] not in allowed:
        raise CommandRejected(f"{topic}: p_des has {sizes['p_des']} entries, the group takes "
                              f"{' or '.join(map(str, allowed))}")
    short = {key: size for key, size in sizes.items() if size != sizes["p_des"]}
    if short:
        raise CommandRejected(f"{topic}: {', '.join(f'{k} has {n} entries' for k, n in short.items())}, p_des has "
                              f"{sizes['p_des']} (hybrid mode needs all five arrays; servo mode is not simulated)")
    values = {key: _finite(getattr(msg, key), f"{topic}: {key}")[:joints] for key in HYBRID_FIELDS}
    return MotorTarget(mode=int(msg.mode), **values)


def decode_chassis_control(msg: MotorControl, topic: str) -> ModuleTargets:
    """Module set points: p_des = steering angles (rad), v_des = linear wheel speeds (m/s), [fl, fr, rear]."""
    for key in ("p_des", "v_des"):
        if len(getattr(msg, key)) != MODULES:
            raise CommandRejected(f"{topic}: {key} has {len(getattr(msg, key))} entries, the chassis takes "
                                  f"{MODULES} [fl, fr, rear]")
    return ModuleTargets(_finite(msg.p_des, f"{topic}: p_des"), _finite(msg.v_des, f"{topic}: v_des"))


def decode_stroke(msg: Float32, topic: str) -> float:
    """A gripper stroke set point (mm), inside 0–100 mm."""
    stroke = float(msg.data)
    low, high = STROKE_MM
    if not (math.isfinite(stroke) and low <= stroke <= high):
        raise CommandRejected(f"{topic}: stroke {stroke} mm is outside [{low:g}, {high:g}] mm")
    return stroke


# --- feedback out -----------------------------------------------------------------------------------------

def stamp(seconds: float) -> Time:
    """A ROS time of ``seconds`` (s since the epoch of the driver's clock)."""
    whole = math.floor(seconds)
    nanosec = min(int(round((seconds - whole) * 1e9)), 999_999_999)
    return Time(sec=int(whole), nanosec=nanosec)


def _doubles(values) -> array.array:
    """A float64 sequence field, built from the bytes (rclpy checks a list element by element)."""
    field = array.array("d")
    field.frombytes(np.ascontiguousarray(values, dtype="<f8").tobytes())
    return field


def joint_state(position, velocity, effort, seconds: float) -> JointState:
    """A JointState with the given fields (no joint names: the driver's layouts are positional)."""
    msg = JointState()
    msg.header.stamp = stamp(seconds)
    msg.position, msg.velocity, msg.effort = _doubles(position), _doubles(velocity), _doubles(effort)
    return msg


def arm_feedback(readings: JointReadings, gripper_joint: float) -> JointState:
    """``[J1..J6, gripper joint]`` in each field. The gripper joint's unit is not documented: the stroke (mm) is
    reported as its position, zero as its velocity and torque."""
    return joint_state(np.append(readings.position, gripper_joint), np.append(readings.velocity, 0.0),
                       np.append(readings.effort, 0.0), readings.stamp)


def torso_feedback(readings: JointReadings) -> JointState:
    """``[J1..J4]``: positions, velocities, and the applied torques in effort (which the document calls unused)."""
    return joint_state(readings.position, readings.velocity, readings.effort, readings.stamp)


def chassis_feedback(readings: ModuleReadings) -> JointState:
    """Steering angles in position; linear wheel speeds and three zeros in velocity; six zeros in effort."""
    velocity = np.zeros(CHASSIS_FIELD_SIZE)
    velocity[:MODULES] = readings.wheel_speed
    return joint_state(readings.steering, velocity, np.zeros(CHASSIS_FIELD_SIZE), readings.stamp)


def gripper_feedback(stroke_mm: float, seconds: float) -> JointState:
    """``[stroke_mm]`` in position; velocity and effort empty."""
    return joint_state([stroke_mm], [], [], seconds)


def status(group: str, errors: Mapping[str, int], seconds: float) -> FeedbackStatus:
    """A group's FeedbackStatus: one entry per joint in error (none: no error), with its code's meaning."""
    msg = FeedbackStatus()
    msg.header.stamp = stamp(seconds)
    msg.name_id = group
    msg.errors = [FeedbackStatusDetail(name=joint, error_code=int(code),
                                       error_description=[DRIVER_ERRORS.get(int(code), "")])
                  for joint, code in errors.items()]
    return msg


def quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix, with w ≥ 0 (``pin.Quaternion(matrix)`` leaks 80 bytes a call in
    pinocchio 3.8.0: ``SE3ToXYZQUAT`` does not)."""
    x, y, z, w = pin.SE3ToXYZQUAT(pin.SE3(np.asarray(rotation, dtype=float), np.zeros(3)))[3:]
    sign = -1.0 if w < 0.0 else 1.0
    return sign * float(x), sign * float(y), sign * float(z), sign * float(w)


def imu(rotation: np.ndarray, angular_velocity: np.ndarray, seconds: float, frame: str,
        acceleration: np.ndarray | None = None) -> Imu:
    """An IMU: orientation ``rotation`` (sensor to world), angular velocity (rad/s, sensor frame) and the specific
    force it measures, ``Rᵀ·(a + (0, 0, g))`` (m/s²) with ``a`` the sensor's acceleration in the world (none: at
    rest)."""
    msg = Imu()
    msg.header.stamp = stamp(seconds)
    msg.header.frame_id = frame
    o = msg.orientation
    o.x, o.y, o.z, o.w = quaternion(rotation)
    w = msg.angular_velocity
    w.x, w.y, w.z = (float(a) for a in angular_velocity)
    a = msg.linear_acceleration
    world = np.array([0.0, 0.0, STANDARD_GRAVITY]) + (0.0 if acceleration is None else np.asarray(acceleration))
    a.x, a.y, a.z = (float(f) for f in np.asarray(rotation, float).T @ world)
    return msg


def bms(voltage: float, current: float, charge: float, seconds: float) -> Bms:
    """The battery: voltage (V), current (A), ``capital`` = state of charge (%)."""
    msg = Bms(voltage=float(voltage), current=float(current), capital=float(charge))
    msg.header.stamp = stamp(seconds)
    return msg


STICK_FIELDS = ("left_x_axis", "left_y_axis", "right_x_axis", "right_y_axis")  # ControllerSignal's axes


def controller_signal(mode: int, sticks: tuple[float, float, float, float], seconds: float) -> ControllerSignalStamped:
    """The remote controller: ``mode`` (:data:`MODE_REMOTE` or :data:`MODE_HOST`) and the stick axes
    (:data:`STICK_FIELDS` order)."""
    msg = ControllerSignalStamped()
    msg.header.stamp = stamp(seconds)
    msg.data.mode = int(mode)
    for name, value in zip(STICK_FIELDS, sticks):
        setattr(msg.data, name, float(value))
    return msg


def base_pose(x: float, y: float, yaw: float, seconds: float) -> PoseStamped:
    """The true base pose (test API): position (m) and yaw (rad) in ``odom``."""
    msg = PoseStamped()
    msg.header.stamp = stamp(seconds)
    msg.header.frame_id = "odom"
    msg.pose.position.x, msg.pose.position.y = float(x), float(y)
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    return msg


TRUE_BASE_FRAME = "sim_true_base_link"


def base_transform(x: float, y: float, yaw: float, seconds: float) -> TFMessage:
    """The true base pose (test API) as the transform ``odom → sim_true_base_link`` for /tf, beside the
    controller's odometry (``odom → base_link``): position (m) and yaw (rad) from the start pose."""
    transform = TransformStamped()
    transform.header.stamp = stamp(seconds)
    transform.header.frame_id, transform.child_frame_id = "odom", TRUE_BASE_FRAME
    transform.transform.translation.x, transform.transform.translation.y = float(x), float(y)
    transform.transform.rotation.z, transform.transform.rotation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    return TFMessage(transforms=[transform])
