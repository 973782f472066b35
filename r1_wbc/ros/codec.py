"""The one place that knows the driver's message layouts (``INTERFACE.md`` section 1).

Decoders turn driver messages into core values (:mod:`r1_wbc.control.state`) and reject messages of the wrong length or
with non-finite values with :class:`CodecError`, naming the field and the expected layout. Encoders turn core
values into messages. Both directions exist for every message, because the simulated R1 speaks the driver's side.

The control loop's hot path skips rclpy's message objects: :func:`parse_joint_state` reads the fields of a
serialized ``sensor_msgs/JointState`` that the decoders use, and :func:`serialize_motor_command` writes a
``hdas_msg/MotorControl`` straight to its serialized form (the OMG CDR encoding rmw_fastrtps uses: a 4-byte
encapsulation header, little-endian primitives each aligned to its size from the end of that header). Both are
checked against rclpy's own serialization in the tests; a message in another encoding goes through rclpy.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from hdas_msg.msg import FeedbackStatus, FeedbackStatusDetail, MotorControl
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float32

from r1_wbc.control.state import ChassisCommand, ChassisFeedback, JointFeedback, MotorCommand, StatusReport
from r1_wbc.robot.model import matrix_quaternion

# Driver layouts: entries per JointState field, and what they are.
ARM_FEEDBACK_LAYOUT = "[J1..J6, gripper_joint]"
ARM_FEEDBACK_SIZE = 7
ARM_JOINTS = 6
TORSO_JOINTS = 4
CHASSIS_MODULES = 3
CHASSIS_VELOCITY_SIZE = 6  # [v_fl, v_fr, v_rear, 0, 0, 0]
STROKE_RANGE_MM = (0.0, 100.0)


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


CDR_LE = b"\x00\x01"  # encapsulation: plain CDR, little-endian
MOTOR_FIELDS = ("p_des", "v_des", "kp", "kd", "t_ff")


@dataclass(frozen=True)
class JointStateFields:
    """What the decoders read of a ``sensor_msgs/JointState``: the stamp (s) and the three value arrays."""

    stamp: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


def parse_joint_state(data: bytes) -> JointStateFields:
    """The stamp and value arrays of a serialized ``sensor_msgs/JointState`` (names are skipped)."""
    if data[:2] != CDR_LE:  # another encoding: rclpy knows it
        msg = deserialize_message(data, JointState)
        return JointStateFields(stamp_to_seconds(msg.header.stamp), np.asarray(msg.position, float),
                                np.asarray(msg.velocity, float), np.asarray(msg.effort, float))
    try:
        body = memoryview(data)[4:]
        sec, nanosec, frame_length = struct.unpack_from("<iII", body, 0)
        offset = _align(12 + frame_length, 4)
        (names,) = struct.unpack_from("<I", body, offset)
        offset += 4
        for _ in range(names):
            offset = _align(offset, 4)
            (length,) = struct.unpack_from("<I", body, offset)
            offset += 4 + length
        arrays = []
        for _ in range(3):
            offset = _align(offset, 4)
            (count,) = struct.unpack_from("<I", body, offset)
            offset += 4
            if count:
                offset = _align(offset, 8)
            arrays.append(np.frombuffer(body, "<f8", count, offset).copy())
            offset += 8 * count
    except (struct.error, ValueError) as exc:
        raise CodecError(f"not a serialized JointState: {exc}") from None
    return JointStateFields(sec + 1e-9 * nanosec, *arrays)


def decode_imu_orientation(data: bytes, topic: str = "imu") -> np.ndarray:
    """The rotation (3×3, sensor frame in the world) of a serialized ``sensor_msgs/Imu``'s orientation quaternion
    ``(x, y, z, w)``, which follows the header as four doubles; it must be finite with a norm within 10 % of 1 (then
    normalised): the zero quaternion some drivers send for "no orientation" is refused."""
    if data[:2] != CDR_LE:
        o = deserialize_message(data, Imu).orientation
        x, y, z, w = o.x, o.y, o.z, o.w
    else:
        try:
            body = memoryview(data)[4:]
            (frame_length,) = struct.unpack_from("<I", body, 8)
            x, y, z, w = struct.unpack_from("<4d", body, _align(12 + frame_length, 8))
        except struct.error as exc:
            raise CodecError(f"{topic}: not a serialized Imu: {exc}") from None
    quaternion = np.array([x, y, z, w])
    norm = float(np.linalg.norm(quaternion))
    if not np.isfinite(quaternion).all() or not 0.9 <= norm <= 1.1:
        raise CodecError(f"{topic}: orientation (x, y, z, w) = {quaternion.tolist()} is not a unit quaternion")
    x, y, z, w = quaternion / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _cdr_string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at ``offset``: its bytes (the alignment to 4 before them included) and the offset after it."""
    raw = text.encode() + b"\x00"
    pad = _align(offset, 4) - offset
    return b"\x00" * pad + struct.pack("<I", len(raw)) + raw, offset + pad + 4 + len(raw)


@functools.lru_cache(maxsize=None)
def _motor_command_layout(name: str, joints: int) -> tuple[bytes, bytes]:
    """The parts of a serialized MotorControl of ``joints`` values per field that do not change with its values:
    the header's ``frame_id`` (empty) and ``name`` with the padding after them, and an array's count."""
    frame, offset = _cdr_string("", 8)
    label, offset = _cdr_string(name, offset)
    return frame + label + b"\x00" * (_align(offset, 4) - offset), struct.pack("<I", joints)


def serialize_motor_command(command: MotorCommand, stamp: float, name: str = "") -> bytes:
    """A hybrid-mode ``hdas_msg/MotorControl`` for one group, serialized (CDR, little-endian); every value must be
    finite. The same bytes as ``serialize_message(encode_motor_command(...))``, without building the message."""
    values = np.array([command.p_des, command.v_des, command.kp, command.kd, command.t_ff], dtype=float)
    if not np.isfinite(values).all():
        key = MOTOR_FIELDS[int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])]
        raise CodecError(f"MotorCommand.{key} holds non-finite values: {np.asarray(getattr(command, key)).tolist()}")
    sec, nanosec = _split_stamp(stamp)
    strings, count = _motor_command_layout(name, values.shape[1])
    rows = values.astype("<f4")
    return b"".join((CDR_LE, b"\x00\x00", struct.pack("<iI", sec, nanosec), strings,
                     count, rows[0].tobytes(), count, rows[1].tobytes(), count, rows[2].tobytes(),
                     count, rows[3].tobytes(), count, rows[4].tobytes(), struct.pack("<B", int(command.mode))))


class JointStateWriter:
    """Serialized ``sensor_msgs/JointState`` messages of fixed joint ``names`` (and header ``frame_id``), written
    without building the message: the bytes up to the position array never change but for the stamp, and the
    three arrays of ``len(names)`` float64 lie at fixed offsets (CDR, little-endian)."""

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        self.size = len(names)
        parts = [struct.pack("<iI", 0, 0)]
        frame, offset = _cdr_string(frame_id, 8)
        parts.append(frame)
        pad = _align(offset, 4) - offset
        parts.append(b"\x00" * pad + struct.pack("<I", self.size))
        offset += pad + 4
        for name in names:
            text, offset = _cdr_string(name, offset)
            parts.append(text)
        head = b"".join(parts)
        arrays = []
        for _ in range(3):
            pad = _align(offset, 4) - offset
            arrays.append(b"\x00" * pad + struct.pack("<I", self.size))
            offset += pad + 4
            if self.size:
                pad = _align(offset, 8) - offset
                arrays[-1] += b"\x00" * pad
                offset += pad
            arrays.append(None)
            offset += 8 * self.size
        self._head, self._counts = CDR_LE + b"\x00\x00" + head[8:], arrays[0::2]

    def serialize(self, stamp: float, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray) -> bytes:
        """The message stamped ``stamp`` (s) with these arrays (``len(names)`` values each, written as float64)."""
        sec, nanosec = _split_stamp(stamp)
        parts = [self._head[:4], struct.pack("<iI", sec, nanosec), self._head[4:]]
        for count, values in zip(self._counts, (position, velocity, effort)):
            values = np.asarray(values, "<f8")
            if values.shape != (self.size,):
                raise CodecError(f"JointState: {values.size} values for {self.size} joints")
            parts += [count, values.tobytes()]
        return b"".join(parts)


class TransformsWriter:
    """Serialized ``tf2_msgs/TFMessage`` messages of fixed ``(parent, child)`` frame pairs, one stamp for all,
    written without building the message: each ``TransformStamped``'s stamp and its seven float64 (translation
    x, y, z; rotation x, y, z, w) lie at offsets fixed by the frame names (CDR, little-endian)."""

    def __init__(self, pairs: Sequence[tuple[str, str]]) -> None:
        template = bytearray(struct.pack("<I", len(pairs)))
        self._stamps, self._values = [], []
        for parent, child in pairs:
            template += b"\x00" * (_align(len(template), 4) - len(template))
            self._stamps.append(4 + len(template))
            template += struct.pack("<iI", 0, 0)
            for name in (parent, child):
                text, _ = _cdr_string(name, len(template))
                template += text
            template += b"\x00" * (_align(len(template), 8) - len(template))
            self._values.append(4 + len(template))
            template += struct.pack("<7d", 0, 0, 0, 0, 0, 0, 1)
        self._template = bytes(CDR_LE + b"\x00\x00" + template)

    def serialize(self, stamp: float, translations: Sequence[Sequence[float]],
                  rotations: Sequence[Sequence[float]]) -> bytes:
        """The message stamped ``stamp`` (s): translation (m) and rotation (quaternion x, y, z, w) per pair."""
        if len(translations) != len(self._values) or len(rotations) != len(self._values):
            raise CodecError(f"TFMessage: {len(translations)} translations and {len(rotations)} rotations for "
                             f"{len(self._values)} frames")
        sec, nanosec = _split_stamp(stamp)
        buffer = bytearray(self._template)
        for at_stamp, at_values, (x, y, z), (qx, qy, qz, qw) in zip(self._stamps, self._values, translations,
                                                                     rotations):
            struct.pack_into("<iI", buffer, at_stamp, sec, nanosec)
            struct.pack_into("<7d", buffer, at_values, x, y, z, qx, qy, qz, qw)
        return bytes(buffer)


class StampedDoublesWriter:
    """Serialized messages made of a ``std_msgs/Header`` of a fixed ``frame_id``, optionally a fixed
    ``child_frame_id`` string, then ``count`` float64 in a row (CDR, little-endian), written without building the
    message: ``geometry_msgs/PoseStamped`` (7: position x, y, z, orientation x, y, z, w),
    ``geometry_msgs/TwistStamped`` (6: linear, angular) and ``nav_msgs/Odometry`` (85: the pose's 7 and its 36
    covariances, the twist's 6 and its 36)."""

    def __init__(self, frame_id: str, count: int, child_frame_id: str | None = None) -> None:
        template = bytearray(struct.pack("<iI", 0, 0))
        for name in (frame_id,) if child_frame_id is None else (frame_id, child_frame_id):
            text, _ = _cdr_string(name, len(template))
            template += text
        template += b"\x00" * (_align(len(template), 8) - len(template))
        self.count = count
        self._head = bytes(CDR_LE + b"\x00\x00" + template[8:])
        self._format = f"<{count}d"

    def serialize(self, stamp: float, values: Sequence[float]) -> bytes:
        """The message stamped ``stamp`` (s) with these ``count`` values."""
        if len(values) != self.count:
            raise CodecError(f"{len(values)} values for a message of {self.count}")
        sec, nanosec = _split_stamp(stamp)
        return b"".join((self._head[:4], struct.pack("<iI", sec, nanosec), self._head[4:],
                         struct.pack(self._format, *values)))


POSE_VALUES, TWIST_VALUES = 7, 6
ODOMETRY_VALUES = POSE_VALUES + 36 + TWIST_VALUES + 36  # pose, its covariance, twist, its covariance


def pose_values(pose: np.ndarray) -> list[float]:
    """The seven values of a ``geometry_msgs/Pose`` for ``pose`` (4×4, m): position, then the orientation's
    quaternion (x, y, z, w)."""
    return [*(float(x) for x in pose[:3, 3]), *matrix_quaternion(pose[:3, :3])]


def stamp_to_seconds(stamp: Time) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _split_stamp(seconds: float) -> tuple[int, int]:
    sec = int(np.floor(seconds))
    return sec, min(round((seconds - sec) * 1e9), 999_999_999)


def seconds_to_stamp(seconds: float) -> Time:
    sec, nanosec = _split_stamp(seconds)
    return Time(sec=sec, nanosec=nanosec)


def _field(values: Sequence[float], what: str, size: int, layout: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (size,):
        raise CodecError(f"{what} has {array.size} entries, expected {size} {layout}")
    if not np.isfinite(array).all():
        bad = [i for i, x in enumerate(array) if not np.isfinite(x)]
        raise CodecError(f"{what} has non-finite entries at indices {bad}: {array.tolist()}")
    return array


def _optional_field(values: Sequence[float], what: str, size: int, layout: str) -> np.ndarray:
    """A field the driver may leave empty ("unused"): empty gives zeros."""
    if len(values) == 0:
        return np.zeros(size)
    return _field(values, what, size, layout)


# --- feedback: driver -> core -------------------------------------------------------------------------------

def _stamp_of(msg: JointState | JointStateFields) -> float:
    return msg.stamp if isinstance(msg, JointStateFields) else stamp_to_seconds(msg.header.stamp)


def decode_arm_feedback(msg: JointState | JointStateFields, topic: str = "arm feedback") -> tuple[JointFeedback, float]:
    """An arm's JointState ``[J1..J6, gripper_joint]`` → (feedback of J1..J6, gripper joint position)."""
    position = _field(msg.position, f"{topic}: position", ARM_FEEDBACK_SIZE, ARM_FEEDBACK_LAYOUT)
    velocity = _field(msg.velocity, f"{topic}: velocity", ARM_FEEDBACK_SIZE, ARM_FEEDBACK_LAYOUT)
    effort = _optional_field(msg.effort, f"{topic}: effort", ARM_FEEDBACK_SIZE, ARM_FEEDBACK_LAYOUT)
    feedback = JointFeedback(position[:ARM_JOINTS], velocity[:ARM_JOINTS], effort[:ARM_JOINTS], _stamp_of(msg))
    return feedback, float(position[ARM_JOINTS])


def decode_torso_feedback(msg: JointState | JointStateFields, topic: str = "torso feedback") -> JointFeedback:
    """The torso's JointState ``[J1..J4]`` (effort unused) → feedback."""
    layout = "[J1..J4]"
    return JointFeedback(_field(msg.position, f"{topic}: position", TORSO_JOINTS, layout),
                         _field(msg.velocity, f"{topic}: velocity", TORSO_JOINTS, layout),
                         _optional_field(msg.effort, f"{topic}: effort", TORSO_JOINTS, layout), _stamp_of(msg))


def decode_chassis_feedback(msg: JointState | JointStateFields, topic: str = "chassis feedback") -> ChassisFeedback:
    """The chassis JointState: position = 3 steering angles, velocity = 3 wheel speeds and 3 zeros."""
    steering = _field(msg.position, f"{topic}: position", CHASSIS_MODULES, "[steer_fl, steer_fr, steer_rear]")
    velocity = _field(msg.velocity, f"{topic}: velocity", CHASSIS_VELOCITY_SIZE,
                      "[v_fl, v_fr, v_rear, 0, 0, 0]")
    return ChassisFeedback(steering, velocity[:CHASSIS_MODULES], _stamp_of(msg))


def decode_gripper_feedback(msg: JointState | JointStateFields, topic: str = "gripper feedback") -> float:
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


def serialize_chassis_command(command: ChassisCommand, stamp: float) -> bytes:
    """:func:`encode_chassis_command`, serialized (see :func:`serialize_motor_command`)."""
    zeros = np.zeros(CHASSIS_MODULES)
    return serialize_motor_command(MotorCommand(np.asarray(command.steering, float),
                                                np.asarray(command.wheel_speed, float), zeros, zeros, zeros),
                                   stamp, name="chassis")


def decode_chassis_command(msg: MotorControl, topic: str = "chassis command") -> ChassisCommand:
    layout = "[fl, fr, rear]"
    return ChassisCommand(_field(msg.p_des, f"{topic}: p_des", CHASSIS_MODULES, layout),
                          _field(msg.v_des, f"{topic}: v_des", CHASSIS_MODULES, layout))


def chassis_twist_type(name: str) -> type:
    """The message class of ``target_speed_chassis`` for ``topics.chassis_target_type`` (``TwistStamped``/``Twist``)."""
    return TwistStamped if name == "TwistStamped" else Twist


def encode_chassis_twist(twist: Sequence[float], stamp: float, type_name: str) -> Twist | TwistStamped:
    """A base twist ``(vx, vy, ω)`` (m/s, m/s, rad/s, base_link) as ``target_speed_chassis`` carries it."""
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.angular.z = (float(v) for v in twist)
    if type_name != "TwistStamped":
        return msg
    stamped = TwistStamped(twist=msg)
    stamped.header.stamp, stamped.header.frame_id = seconds_to_stamp(stamp), "base_link"
    return stamped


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


def encode_pose_stamped(pose: np.ndarray, frame: str, stamp: float = 0.0, position_only: bool = False) -> PoseStamped:
    """``pose`` (4×4, m) in ``frame`` as a PoseStamped stamped ``stamp`` (s, ROS time; 0: unstamped);
    ``position_only``: the all-zero orientation that asks hand targets and the planner for the position only."""
    msg = PoseStamped()
    msg.header.stamp = seconds_to_stamp(stamp)
    msg.header.frame_id = frame
    values = pose_values(pose)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = values[:3]
    orientation = msg.pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = (0.0, 0.0, 0.0, 0.0) if position_only else values[3:]
    return msg
