"""Events: what a tick of the core has to say (a mode change, a refused step, a safety transition), as values.

The core returns them with its results; the ROS node logs them (and keeps the latest for the status). No module
collects them in a list for somebody else to clear.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Level(IntEnum):
    """How much an event matters, as the log levels have it."""

    INFO = 20
    WARNING = 30
    ERROR = 40


@dataclass(frozen=True)
class Event:
    """One sentence for the log: ``source`` (a group, ``safety``, ``ik``, ...) and ``text``."""

    level: Level
    source: str
    text: str

    def __str__(self) -> str:
        return f"{self.source}: {self.text}"
