"""The one place that knows the driver's message layouts (``INTERFACE.md`` section 1).

Decoders turn driver messages into core values (:mod:`r1_wbc.control.state`) and reject messages of the wrong length or
with non-finite values with :class:`CodecError`, naming the field and the expected layout. Encoders turn core
values into messages. Both directions exist for every message, because the simulated R1 speaks the driver's side.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from hdas_msg.msg import FeedbackStatus, FeedbackStatusDetail, MotorControl
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32

from r1_wbc.control.state import ChassisCommand, ChassisFeedback, JointFeedback, MotorCommand, StatusReport

# Driver layouts: entries per JointState field, and what they are.
ARM_FEEDBACK_LAYOUT = "[J1..J6, gripper_joint]"
ARM_FEEDBACK_SIZE = 7
ARM_JOINTS = 6
TORSO_JOINTS = 4
CHASSIS_MODULES = 3
CHASSIS_VELOCITY_SIZE = 6  # [v_fl, v_fr, v_rear, 0, 0, 0]
STROKE_RANGE_MM = (0.0, 100.0)
# ControllerSignal.mode: who drives the chassis.
MODE_REMOTE = 2  # the remote controller
MODE_HOST = 5    # the host computer (this stack)


class CodecError(ValueError):
    """A message does not have the driver's layout, or holds a non-finite value."""


def raw_header_stamp(data: bytes) -> tuple[int, int]:
    """``(sec, nanosec)`` of the ``std_msgs/Header`` that opens a serialized (CDR) message, without deserializing it:
    after the 4-byte encapsulation header (``00 01``: little-endian, ``00 00``: big-endian) come int32 sec and
    uint32 nanosec."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        raise CodecError(f"not a CDR message with a header: {bytes(data[:4]).hex()}")
    order = "little" if data[1] == 1 else "big"
    return int.from_bytes(data[4:8], order, signed=True), int.from_bytes(data[8:12], order)


def stamp_to_seconds(stamp: Time) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def seconds_to_stamp(seconds: float) -> Time:
    sec = int(np.floor(seconds))
    return Time(sec=sec, nanosec=min(round((seconds - sec) * 1e9), 999_999_999))


def _field(values: Sequence[float], what: str, size: int, layout: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (size,):
        raise CodecError(f"{what} has {array.size} entries, expected {size} {layout}")
    if not np.all(np.isfinite(array)):
        bad = [i for i, x in enumerate(array) if not np.isfinite(x)]
        raise CodecError(f"{what} has non-finite entries at indices {bad}: {array.tolist()}")
    return array


def _optional_field(values: Sequence[float], what: str, size: int, layout: str) -> np.ndarray:
    """A field the driver may leave empty ("unused"): empty gives zeros."""
    if len(values) == 0:
        return np.zeros(size)
    return _field(values, what, size, layout)


# --- feedback: driver -> core -------------------------------------------------------------------------------

def decode_arm_feedback(msg: JointState, topic: str = "arm feedback") -> tuple[JointFeedback, float]:
    """An arm's JointState ``[J1..J6, gripper_joint]`` → (feedback of J1..J6, gripper joint position)."""
    position = _field(msg.position, f"{topic}: position", ARM_FEEDBACK_SIZE, ARM_FEEDBACK_LAYOUT)
    velocity = _field(msg.velocity, f"{topic}: velocity", ARM_FEEDBACK_SIZE, ARM_FEEDBACK_LAYOUT)
    effort = _optional_field(msg.effort, f"{topic}: effort", ARM_FEEDBACK_SIZE, ARM_FEEDBACK_LAYOUT)
    feedback = JointFeedback(position[:ARM_JOINTS], velocity[:ARM_JOINTS], effort[:ARM_JOINTS],
                             stamp_to_seconds(msg.header.stamp))
    return feedback, float(position[ARM_JOINTS])


def decode_torso_feedback(msg: JointState, topic: str = "torso feedback") -> JointFeedback:
    """The torso's JointState ``[J1..J4]`` (effort unused) → feedback."""
    layout = "[J1..J4]"
    return JointFeedback(_field(msg.position, f"{topic}: position", TORSO_JOINTS, layout),
                         _field(msg.velocity, f"{topic}: velocity", TORSO_JOINTS, layout),
                         _optional_field(msg.effort, f"{topic}: effort", TORSO_JOINTS, layout),
                         stamp_to_seconds(msg.header.stamp))


def decode_chassis_feedback(msg: JointState, topic: str = "chassis feedback") -> ChassisFeedback:
    """The chassis JointState: position = 3 steering angles, velocity = 3 wheel speeds and 3 zeros."""
    steering = _field(msg.position, f"{topic}: position", CHASSIS_MODULES, "[steer_fl, steer_fr, steer_rear]")
    velocity = _field(msg.velocity, f"{topic}: velocity", CHASSIS_VELOCITY_SIZE,
                      "[v_fl, v_fr, v_rear, 0, 0, 0]")
    return ChassisFeedback(steering, velocity[:CHASSIS_MODULES], stamp_to_seconds(msg.header.stamp))


def decode_gripper_feedback(msg: JointState, topic: str = "gripper feedback") -> float:
    """A gripper's JointState: position = ``[stroke_mm]``, 0–100 mm."""
    (stroke_mm,) = _field(msg.position, f"{topic}: position", 1, "[stroke_mm]")
    return float(stroke_mm)


def decode_status(msg: FeedbackStatus, group: str) -> StatusReport:
    """A group's FeedbackStatus → error code per joint name. Every listed entry is an error (codes 0 and 1 both
    mean "disabled"); a status with no entries means no error."""
    errors = {detail.name or f"{msg.name_id}[{i}]": int(detail.error_code) for i, detail in enumerate(msg.errors)}
    return StatusReport(group, errors, stamp_to_seconds(msg.header.stamp))


def encode_joint_state(position: Sequence[float], velocity: Sequence[float], effort: Sequence[float],
                       stamp: float, names: Sequence[str] = ()) -> JointState:
    """A JointState with the given fields (the driver's feedback side)."""
    msg = JointState()
    msg.header.stamp = seconds_to_stamp(stamp)
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    msg.velocity = [float(x) for x in velocity]
    msg.effort = [float(x) for x in effort]
    return msg


def encode_arm_feedback(feedback: JointFeedback, gripper_joint: float) -> JointState:
    return encode_joint_state([*feedback.position, gripper_joint], [*feedback.velocity, 0.0],
                              [*feedback.effort, 0.0], feedback.stamp)


def encode_torso_feedback(feedback: JointFeedback) -> JointState:
    return encode_joint_state(feedback.position, feedback.velocity, feedback.effort, feedback.stamp)


def encode_chassis_feedback(feedback: ChassisFeedback) -> JointState:
    return encode_joint_state(feedback.steering, [*feedback.wheel_speed, 0.0, 0.0, 0.0],
                              [0.0] * CHASSIS_VELOCITY_SIZE, feedback.stamp)


def encode_gripper_feedback(stroke_mm: float, stamp: float) -> JointState:
    return encode_joint_state([stroke_mm], [], [], stamp)


def encode_status(report: StatusReport, descriptions: Mapping[int, str]) -> FeedbackStatus:
    """A FeedbackStatus listing the joints in error (none: no error), each with its code's meaning."""
    msg = FeedbackStatus()
    msg.header.stamp = seconds_to_stamp(report.stamp)
    msg.name_id = report.group
    msg.errors = [FeedbackStatusDetail(name=name, error_code=code, error_description=[descriptions.get(code, "")])
                  for name, code in report.errors.items()]
    return msg


# --- commands: core -> driver -------------------------------------------------------------------------------

def encode_motor_command(command: MotorCommand, stamp: float, name: str = "") -> MotorControl:
    """A hybrid-mode MotorControl for one group; every value must be finite."""
    arrays = {key: np.asarray(getattr(command, key), dtype=float) for key in ("p_des", "v_des", "kp", "kd", "t_ff")}
    for key, values in arrays.items():
        if not np.all(np.isfinite(values)):
            raise CodecError(f"MotorCommand.{key} holds non-finite values: {values.tolist()}")
    msg = MotorControl()
    msg.header.stamp = seconds_to_stamp(stamp)
    msg.name = name
    msg.p_des, msg.v_des, msg.kp, msg.kd, msg.t_ff = (arrays[k].tolist() for k in
                                                       ("p_des", "v_des", "kp", "kd", "t_ff"))
    msg.mode = int(command.mode)
    return msg


def decode_motor_command(msg: MotorControl, joints: int, topic: str = "motor command",
                         optional_extra: int = 0) -> MotorCommand:
    """A MotorControl for a group of ``joints`` motors (``joints + optional_extra`` entries also accepted,
    e.g. an arm command that carries the gripper joint as a 7th entry; the extra entries are dropped)."""
    size = len(msg.p_des)
    if size not in (joints, joints + optional_extra):
        allowed = f"{joints}" + (f" or {joints + optional_extra}" if optional_extra else "")
        raise CodecError(f"{topic}: p_des has {size} entries, expected {allowed}")
    layout = "(one per joint, like p_des)"
    values = {key: _field(getattr(msg, key), f"{topic}: {key}", size, layout)[:joints]
              for key in ("p_des", "v_des", "kp", "kd", "t_ff")}
    return MotorCommand(mode=int(msg.mode), **values)


def encode_chassis_command(command: ChassisCommand, stamp: float) -> MotorControl:
    """``control_chassis``: p_des = three steering angles (rad), v_des = three wheel speeds (m/s); rest unused."""
    zeros = np.zeros(CHASSIS_MODULES)
    return encode_motor_command(MotorCommand(np.asarray(command.steering, float),
                                             np.asarray(command.wheel_speed, float), zeros, zeros, zeros),
                                stamp, name="chassis")


def decode_chassis_command(msg: MotorControl, topic: str = "chassis command") -> ChassisCommand:
    layout = "[fl, fr, rear]"
    return ChassisCommand(_field(msg.p_des, f"{topic}: p_des", CHASSIS_MODULES, layout),
                          _field(msg.v_des, f"{topic}: v_des", CHASSIS_MODULES, layout))


def encode_stroke(stroke_mm: float) -> Float32:
    """A gripper stroke command (mm), inside 0–100 mm."""
    return Float32(data=float(_check_stroke(stroke_mm, "gripper stroke")))


def decode_stroke(msg: Float32, topic: str = "gripper stroke") -> float:
    return _check_stroke(msg.data, topic)


def _check_stroke(stroke_mm: float, what: str) -> float:
    value = float(stroke_mm)
    low, high = STROKE_RANGE_MM
    if not np.isfinite(value) or not low <= value <= high:
        raise CodecError(f"{what}: {value} mm is outside [{low:g}, {high:g}] mm")
    return value
