"""Pure pieces of the operator UI: the base pad's twist, the status panel's text (no viser, no ROS)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class PadLimits:
    """The base pad: an offset of ``reach_m`` (m) from its home commands ``max_linear_m_s`` (m/s), a turn of
    ``reach_rad`` (rad) commands ``max_angular_rad_s`` (rad/s); offsets under ``dead_zone`` (a share of the reach,
    0–1) command nothing."""

    max_linear_m_s: float = 0.3
    max_angular_rad_s: float = 0.6
    reach_m: float = 0.25
    reach_rad: float = math.pi / 2.0
    dead_zone: float = 0.05

    def __post_init__(self) -> None:
        for name in ("max_linear_m_s", "max_angular_rad_s", "reach_m", "reach_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"pad {name} must be a positive finite number, got {value}")
        if not 0.0 <= self.dead_zone < 1.0:
            raise ValueError(f"pad dead_zone must be in [0, 1), got {self.dead_zone}")


def _axis(share: float, dead_zone: float) -> float:
    """A pad axis: ``share`` of the reach (any sign) → command share in [-1, 1], zero inside the dead zone."""
    share = max(-1.0, min(1.0, share))
    if abs(share) <= dead_zone:
        return 0.0
    return math.copysign((abs(share) - dead_zone) / (1.0 - dead_zone), share)


def pad_twist(offset_xy: Sequence[float], yaw_rad: float, limits: PadLimits) -> tuple[float, float, float]:
    """The base twist (vx, vy in m/s, wz in rad/s, base_link) for the pad moved by ``offset_xy`` (m, in the
    pad's home frame, which is base-aligned) and turned by ``yaw_rad``. Linear speed is capped as a vector."""
    dx, dy = float(offset_xy[0]), float(offset_xy[1])
    if not all(math.isfinite(v) for v in (dx, dy, yaw_rad)):
        raise ValueError(f"pad offset must be finite, got {dx}, {dy}, {yaw_rad}")
    norm = math.hypot(dx, dy) / limits.reach_m
    scale = _axis(norm, limits.dead_zone) / norm if norm > 0.0 else 0.0
    wz = _axis(yaw_rad / limits.reach_rad, limits.dead_zone) * limits.max_angular_rad_s
    return (dx / limits.reach_m * scale * limits.max_linear_m_s,
            dy / limits.reach_m * scale * limits.max_linear_m_s, wz)


def yaw_of(wxyz: Sequence[float]) -> float:
    """Rotation about z (rad, in (-pi, pi]) of a quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


STALE_S = 2.0  # a status older than this (s) is marked stale
LATE_SHARE = 0.05  # a loop with more of its ticks late than this is marked (as in /diagnostics)


def _code(text: str) -> str:
    """Free text (a rejection, a guard report) as inline Markdown code, so it is shown as written."""
    return "`" + text.replace("`", "'") + "`"


def _group_line(group: Any) -> str:
    """One group of the status: mode, safety state (and why, when not ok), an arm's target error and what limits
    it."""
    line = f"- {group.name}: {group.mode or '?'}, "
    if group.safety_state == "ok":
        line += "ok"
    else:
        line += f"**{group.safety_state}**" + (f" ({group.safety_reason})" if group.safety_reason else "")
    if group.has_target:
        line += f"; target error {group.target_position_error * 1000.0:.1f} mm, " \
                f"{math.degrees(group.target_orientation_error):.1f}°"
        if group.limited_by:
            line += f", **limited by {group.limited_by}**"
    return line


def _battery_line(battery: Any) -> str:
    if not math.isfinite(battery.charge):
        return f"battery: **{battery.level}** (no report)"
    text = f"battery {battery.charge:.1f} %, {battery.voltage:.1f} V, {battery.current:.1f} A"
    if battery.level == "ok":
        return text
    return f"{text}, **{battery.level}**" + (f": {battery.reason}" if battery.reason else "")


def format_status(status: Any | None, age_s: float) -> str:
    """Markdown for the status panel from an ``r1_wbc_msgs/ControllerStatus`` (read by its fields, so any object
    with them will do; None: none received yet), received ``age_s`` (s) ago: the age (stale after
    :data:`STALE_S`), the loop's rate and late share, the e-stop, the battery, the remote's mode, each group, the
    latest rejected command and the output guard's corrections."""
    if status is None:
        return "*no status from the controller yet*"
    lines = [f"status {age_s:.1f} s old" + (" (**stale**: is the controller running?)" if age_s > STALE_S else "")]
    if not status.commanding:
        lines.append(f"**not commanding**: no feedback yet from {', '.join(status.missing) or '?'}")
    loop = status.loop
    late = f"{loop.late_share:.1%} of ticks late"
    lines.append(f"loop {loop.rate_hz:.1f} Hz of {loop.target_rate_hz:g}, "
                 + (f"**{late}**" if loop.late_share > LATE_SHARE else late))
    lines.append(f"**e-stop: {status.estop}**" if status.estop else "e-stop released")
    lines.append(_battery_line(status.battery))
    chassis = status.chassis
    remote = {0: "no /controller report yet", 2: "mode 2 (remote controller)", 5: "mode 5 (host)"}.get(
        chassis.remote_mode, f"mode {chassis.remote_mode}")
    lines.append(f"remote: {remote}; base driven by {chassis.driven_by}")
    lines.append("\n".join(_group_line(group) for group in status.groups))
    lines.append(f"rejected: {status.rejected_count} since start, latest {_code(status.rejected[-1])}"
                 if status.rejected else "no rejected command")
    guard = f"output guard: {status.guard_corrected} of {status.guard_checked} commands corrected"
    lines.append(guard + (f", latest {_code(status.guard_reports[-1])}" if status.guard_reports else ""))
    return "\n\n".join(lines)
