"""The controller's status as messages: the typed ``r1_wbc_msgs/ControllerStatus`` (``/r1_wbc/status``, read by our
UI, task link and run records as fields) and a ``diagnostic_msgs/DiagnosticArray`` (``/diagnostics``, for people and
generic tools such as rqt_robot_monitor), written from the same status message.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, Twist
from r1_wbc_msgs.msg import BatteryStatus, ChassisStatus, ControllerStatus, GroupStatus, LoopStatus

from r1_wbc.control.commands import in_base
from r1_wbc.control.controller import GRIPPERS
from r1_wbc.control.loop import LoopReport
from r1_wbc.control.state import RobotState
from r1_wbc.robot.model import ARMS, GROUP_JOINTS, MOTOR_GROUPS, matrix_quaternion
from r1_wbc.ros.codec import seconds_to_stamp
from r1_wbc.safety.supervisor import CHASSIS, SUPERVISED, SafeState
from r1_wbc.safety.tick import SupervisedTick

STATUS_LEVELS = {SafeState.OK.value: DiagnosticStatus.OK, SafeState.HOLD.value: DiagnosticStatus.WARN,
                 SafeState.STOPPED.value: DiagnosticStatus.WARN,
                 SafeState.YIELDED.value: DiagnosticStatus.WARN, SafeState.DAMPED.value: DiagnosticStatus.ERROR}
BATTERY_LEVELS = {"ok": DiagnosticStatus.OK, "critical": DiagnosticStatus.ERROR}


def _pose(matrix: np.ndarray) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in matrix[:3, 3])
    orientation = pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = matrix_quaternion(matrix[:3, :3])
    return pose


def _twist(values: np.ndarray) -> Twist:
    twist = Twist()
    twist.linear.x, twist.linear.y, twist.angular.z = (float(v) for v in values)
    return twist


def loop_status(report: LoopReport) -> LoopStatus:
    return LoopStatus(rate_hz=report.rate_hz, target_rate_hz=report.target_rate_hz, tick_p50=report.tick_p50_s,
                      tick_p99=report.tick_p99_s, tick_max=report.tick_max_s, gap_p99=report.gap_p99_s,
                      gap_max=report.gap_max_s, late_share=report.late_share, ticks=report.ticks,
                      late_ticks=report.late_ticks, missed_deadlines=report.missed_deadlines)


@dataclass(frozen=True)
class NodeReport:
    """What the node itself keeps for the status: who it is and when it started (s, wall clock), the latest
    rejections (newest last) and their count,
    the latest clamped twists and guard corrections, the clock offsets it saw (s), and the planner link's state."""

    controller_id: str
    started_at: float
    rejected: Sequence[str]
    rejected_count: int
    chassis_warnings: Sequence[str]
    guard_reports: Sequence[str]
    driver_clock_offset: float
    client_clock_offset: float
    planner: str = "off"


def controller_status(tick: SupervisedTick, state: RobotState, now: float, stamp: float, loop: LoopReport,
                      node: NodeReport) -> ControllerStatus:
    """The status at ``now`` (s, monotonic), stamped ``stamp`` (s, ROS time). Call it at status rate, not every
    tick (it may compute every collision pair's distance)."""
    battery = tick.supervisor.battery.status
    msg = ControllerStatus(controller_id=node.controller_id, started_at=node.started_at, commanding=tick.started,
                           planner=node.planner,
                           missing=state.missing(),
                           driver_clock_offset=node.driver_clock_offset, client_clock_offset=node.client_clock_offset,
                           loop=loop_status(loop), estop=tick.supervisor.estop, guard_checked=tick.guard.checked,
                           battery=BatteryStatus(level=battery.level.value, critical=battery.critical,
                                                 voltage=battery.voltage, current=battery.current,
                                                 charge=battery.charge, age=battery.age, reason=battery.reason),
                           guard_corrected=tick.guard.corrected, guard_reports=list(node.guard_reports),
                           rejected_count=node.rejected_count, rejected=list(node.rejected))
    msg.header.stamp = seconds_to_stamp(stamp)
    controller, supervisor = tick.controller, tick.supervisor
    ik = controller.ik_status(now) if tick.started else None
    if ik is not None:
        msg.ik_solve_time, msg.min_collision_distance, msg.closest_pair = ik.solve_time, ik.min_distance, \
            ik.closest_pair
    for group in SUPERVISED:
        safety = supervisor.groups[group]
        status = GroupStatus(name=group, safety_state=safety.state.value, safety_reason=safety.reason,
                             driver_error=safety.fault, feedback_age=supervisor.age(group, now))
        if group in MOTOR_GROUPS:
            status.mode = controller.modes[group].value
            status.gain_scale = controller.gain_scale[group]
            status.command_note = controller.notes[group]
            status.torque_limited = [j for j in GROUP_JOINTS[group] if j in controller.clamped_joints]
            if tick.started:
                status.tracking_error = float(np.abs(state.position(group) - controller.q_c[group]).max())
        if group in ARMS:
            target = controller.hand_targets[group]
            status.has_target = target is not None
            if target is not None:
                status.target_frame = target.frame
                status.target = _pose(in_base(tick.robot, controller.commanded_configuration(), target,
                                              tick.chassis.odometry.pose()))
                status.held_in_world = group in controller.held_in_world
                hand = ik.hands.get(group) if ik is not None else None
                if hand is not None:
                    status.target_position_error = hand.position_error
                    status.target_orientation_error = hand.orientation_error
                    status.limited_by = hand.reason
        if group in GRIPPERS:
            status.mode = "stroke"
            status.stroke_mm = float(controller.stroke_mm.get(group, state.stroke_mm.get(group, 0.0)))
        if group == CHASSIS:
            status.mode = tick.chassis.mode
        msg.groups.append(status)
    chassis, odometry = tick.chassis, tick.chassis.odometry
    driven_by = "hand targets" if tick.hands_drive_base else chassis.driven_by
    msg.chassis = ChassisStatus(mode=chassis.mode, remote_mode=tick.remote_mode, driven_by=driven_by,
                                follows_hands=tick.base_follows_hands,
                                target=_twist(chassis.target),
                                commanded=_twist(chassis.commanded_twist),
                                measured=_twist(odometry.twist.as_array()), slip_residual=odometry.slip,
                                odom_x=odometry.x, odom_y=odometry.y, odom_yaw=odometry.yaw,
                                tip_over_margin=float(chassis.margin.acceleration), limited_by=chassis.limited_by,
                                command_timeouts=chassis.command_timeouts, warnings=list(node.chassis_warnings))
    return msg


def _values(message, prefix: str = "") -> list[KeyValue]:
    """Every field of ``message`` as key/value text, nested messages flattened with dotted keys."""
    values = []
    for name in message.get_fields_and_field_types():
        value = getattr(message, name)
        if hasattr(value, "get_fields_and_field_types"):
            values += _values(value, f"{prefix}{name}.")
        elif isinstance(value, float):
            values.append(KeyValue(key=prefix + name, value=f"{value:.6g}"))
        elif isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
            values.append(KeyValue(key=prefix + name, value=", ".join(str(v) for v in value)))
        else:
            values.append(KeyValue(key=prefix + name, value=str(value)))
    return values


def diagnostics(status: ControllerStatus) -> DiagnosticArray:
    """The status as a DiagnosticArray: one entry per group (level from its safety state), one for the loop, one
    for the safety supervisor and one for the commands."""
    entries = []
    for group in status.groups:
        level = STATUS_LEVELS.get(group.safety_state, DiagnosticStatus.WARN)
        message = group.mode + (f" ({group.safety_state}: {group.safety_reason})" if group.safety_reason else "")
        if group.limited_by:
            level, message = max(level, DiagnosticStatus.WARN), f"{message}; target not reached: {group.limited_by}"
        entries.append(DiagnosticStatus(level=level, name=f"r1_wbc/{group.name}", message=message, hardware_id="r1",
                                        values=[v for v in _values(group) if v.key != "name"]))
    loop = status.loop
    late = loop.late_share > 0.05
    entries.append(DiagnosticStatus(level=DiagnosticStatus.WARN if late else DiagnosticStatus.OK, name="r1_wbc/loop",
                                    message=f"control loop at {loop.rate_hz:.1f} Hz of {loop.target_rate_hz:g}, "
                                            f"{loop.late_share:.1%} of ticks late", hardware_id="r1",
                                    values=_values(loop)))
    safety_level = DiagnosticStatus.ERROR if status.estop else DiagnosticStatus.OK
    entries.append(DiagnosticStatus(level=safety_level, name="r1_wbc/safety", hardware_id="r1",
                                    message=status.estop or f"{status.guard_corrected} of {status.guard_checked} "
                                                            "commands corrected by the output guard",
                                    values=[KeyValue(key="guard_reports", value="; ".join(status.guard_reports))]))
    battery = status.battery
    charge = f"{battery.charge:.1f} %, {battery.voltage:.1f} V" if math.isfinite(battery.charge) else "no report"
    entries.append(DiagnosticStatus(level=BATTERY_LEVELS.get(battery.level, DiagnosticStatus.WARN),
                                    name="r1_wbc/battery", hardware_id="r1",
                                    message=f"{battery.level}: {charge}" + (f"; {battery.reason}" if battery.reason
                                                                           else ""),
                                    values=_values(battery)))
    entries.append(DiagnosticStatus(level=DiagnosticStatus.WARN if status.rejected else DiagnosticStatus.OK,
                                    name="r1_wbc/commands", hardware_id="r1",
                                    message=status.rejected[-1] if status.rejected else "no rejected command",
                                    values=[KeyValue(key="rejected_count", value=str(status.rejected_count))]))
    msg = DiagnosticArray(status=entries)
    msg.header = status.header
    return msg
