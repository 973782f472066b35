"""Pure pieces of the operator UI: the base pad's twist, status parsing and formatting (no viser, no ROS)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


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


def parse_vector(text: str, size: int = 3) -> np.ndarray | None:
    """A status value written by numpy (``"[0.1 -0.2  0.3]"``) → array, or None if it is not ``size`` numbers
    (e.g. ``"none"``)."""
    try:
        values = np.array([float(v) for v in text.strip().strip("[]").replace(",", " ").split()])
    except ValueError:
        return None
    if values.shape != (size,) or not np.all(np.isfinite(values)):
        return None
    return values


@dataclass(frozen=True)
class StatusEntry:
    """One diagnostic status as the controller published it: level 0–3, message, key/value pairs."""

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...]


def format_status(entries: Sequence[StatusEntry], age_s: float | None) -> str:
    """Markdown for the status panel: every entry with its level, message and values, whatever its name, and how
    old the last status is (``age_s``, s; None: none received)."""
    if age_s is None:
        return "*no status from the controller yet*"
    lines = [f"status {age_s:.1f} s old" + (" (**stale**: is the controller running?)" if age_s > 2.0 else "")]
    for entry in entries:
        level = LEVEL_NAMES.get(entry.level, str(entry.level))
        marker = "" if entry.level == 0 else "**"
        lines.append(f"\n{marker}{entry.name}{marker}: {level}, {entry.message}")
        lines.extend(f"- {key}: `{value}`" for key, value in entry.values)
    return "\n".join(lines)
