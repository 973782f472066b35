"""The battery as the safety supervisor sees it (``/hdas/bms``; ``battery`` in configs/r1.yaml). No ROS here.

Levels of :class:`BatteryStatus`, from the latest report and its age (s since it arrived):

- ``missing``: no report yet; ``stale``: the latest is older than ``stale_timeout``; ``invalid``: the latest has a
  charge outside 0..100 % or a non-finite value (it is ignored). None of these is taken for an empty battery: the
  critical latch keeps what the last valid report set.
- ``ok``, ``low`` (charge below ``warning_charge``), ``critical`` (the latch: set when the charge falls below
  ``critical_charge``, released only once it is above ``warning_charge`` again, so that a charge hovering at the
  critical level does not toggle the robot between stopping and moving).

Events: a warning on entering ``low`` or ``critical`` and again every ``warning_period`` while below the warning
level; an error when the latch engages; an info when it releases; a warning on entering ``missing`` (only once the
report is ``stale_timeout`` late from the first look), ``stale`` or ``invalid``. While :attr:`BatteryStatus.critical`,
the supervisor stops and holds the arms, the torso and the base and refuses their new targets
(:mod:`r1_wbc.safety.supervisor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from r1_wbc.control.events import Event, Level
from r1_wbc.control.state import BatteryReading
from r1_wbc.robot.config import BatteryConfig

SOURCE = "battery"


class BatteryLevel(str, Enum):
    OK = "ok"
    LOW = "low"
    CRITICAL = "critical"
    STALE = "stale"
    MISSING = "missing"
    INVALID = "invalid"


@dataclass(frozen=True)
class BatteryStatus:
    """The battery's level, the latest valid report (voltage V, current A, charge %; NaN: none), its age (s; inf:
    none), whether the critical latch is engaged, and the reason it gives ("" when not)."""

    level: BatteryLevel = BatteryLevel.MISSING
    voltage: float = math.nan
    current: float = math.nan
    charge: float = math.nan
    age: float = math.inf
    critical: bool = False
    reason: str = ""


def _valid(reading: BatteryReading) -> bool:
    return (math.isfinite(reading.voltage) and math.isfinite(reading.current) and math.isfinite(reading.charge)
            and 0.0 <= reading.charge <= 100.0)


class BatteryMonitor:
    """Levels, the critical latch and the warnings of the battery; :meth:`assess` once per tick."""

    def __init__(self, config: BatteryConfig) -> None:
        self.config = config
        self.status = BatteryStatus()
        self._valid: BatteryReading | None = None  # the latest valid report
        self._first_look: float | None = None
        self._missing_warned = False
        self._warned_at: float | None = None       # the latest low-charge warning (s)

    def assess(self, reading: BatteryReading | None, now: float) -> list[Event]:
        """Update :attr:`status` from the latest ``reading`` at ``now`` (s, monotonic); returns the events."""
        config, previous = self.config, self.status
        events: list[Event] = []
        if self._first_look is None:
            self._first_look = now
        if reading is not None and _valid(reading):
            self._valid = reading
        latched = previous.critical
        valid = self._valid
        if reading is None:
            level = BatteryLevel.MISSING
        elif valid is not reading:
            level = BatteryLevel.INVALID
        elif now - reading.received > config.stale_timeout:
            level = BatteryLevel.STALE
        else:
            if reading.charge < config.critical_charge and not latched:
                latched = True
                events.append(Event(Level.ERROR, SOURCE, f"critical: {reading.charge:.1f} % (below "
                                                         f"{config.critical_charge:g} %): arms, torso and base stop "
                                                         "and hold, new motion refused"))
            elif reading.charge > config.warning_charge and latched:
                latched = False
                events.append(Event(Level.INFO, SOURCE, f"charge {reading.charge:.1f} % (above "
                                                        f"{config.warning_charge:g} %): motion accepted again"))
            level = (BatteryLevel.CRITICAL if latched else
                     BatteryLevel.LOW if reading.charge < config.warning_charge else BatteryLevel.OK)
        if level == BatteryLevel.MISSING:
            if not self._missing_warned and now - self._first_look > config.stale_timeout:
                self._missing_warned = True
                events.append(Event(Level.WARNING, SOURCE, f"no report on the battery topic in "
                                                           f"{now - self._first_look:.1f} s"))
        elif level != previous.level:
            events += self._level_events(level, reading, now)
        if valid is not None and valid.charge < config.warning_charge and level in (BatteryLevel.LOW,
                                                                                   BatteryLevel.CRITICAL):
            if self._warned_at is None or now - self._warned_at >= config.warning_period:
                self._warned_at = now
                events.append(Event(Level.WARNING, SOURCE, f"low: {valid.charge:.1f} % (warning below "
                                                           f"{config.warning_charge:g} %), {valid.voltage:.1f} V"))
        elif level == BatteryLevel.OK:
            self._warned_at = None
        reason = ""
        if latched:
            reason = (f"battery critical: {valid.charge:.1f} % (below {config.critical_charge:g} %; motion resumes "
                      f"above {config.warning_charge:g} %)")
        self.status = BatteryStatus(level, *((valid.voltage, valid.current, valid.charge) if valid is not None
                                             else (math.nan,) * 3),
                                    math.inf if valid is None else max(now - valid.received, 0.0), latched, reason)
        return events

    def _level_events(self, level: BatteryLevel, reading: BatteryReading, now: float) -> list[Event]:
        config = self.config
        if level == BatteryLevel.STALE:
            return [Event(Level.WARNING, SOURCE, f"no report for {now - reading.received:.1f} s (stale after "
                                                 f"{config.stale_timeout:g} s); the last charge is kept")]
        if level == BatteryLevel.INVALID:
            return [Event(Level.WARNING, SOURCE, f"report ignored: charge {reading.charge} %, {reading.voltage} V, "
                                                 f"{reading.current} A (charge must be 0..100 %, all finite)")]
        return []
