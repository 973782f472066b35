"""Timing of a fixed-rate control loop: achieved rate, tick compute time, missed deadlines."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LoopReport:
    """What :class:`LoopTiming` measured.

    ``rate_hz`` = (ticks in the window − 1) / (time between the window's first and last tick start), s⁻¹;
    ``tick_p50_s``/``tick_p99_s``: percentiles of the compute time of a tick over the window, s;
    ``ticks`` and ``missed_deadlines`` count since start: a deadline is missed when a tick starts more than
    ``MISS_FACTOR`` periods after the one before it (the loop skipped or slipped a cycle).
    """

    rate_hz: float
    tick_p50_s: float
    tick_p99_s: float
    tick_max_s: float
    ticks: int
    missed_deadlines: int

    def as_dict(self) -> dict[str, float | int]:
        return {"rate_hz": self.rate_hz, "tick_p50_s": self.tick_p50_s, "tick_p99_s": self.tick_p99_s,
                "tick_max_s": self.tick_max_s, "ticks": self.ticks, "missed_deadlines": self.missed_deadlines}


class LoopTiming:
    """Records the start time (s, monotonic) and compute time (s) of every tick of a loop of period ``period_s``."""

    MISS_FACTOR = 1.5

    def __init__(self, period_s: float, window: int = 1000) -> None:
        self.period_s = period_s
        self.starts: deque[float] = deque(maxlen=window)
        self.durations: deque[float] = deque(maxlen=window)
        self.ticks = 0
        self.missed_deadlines = 0

    def record(self, start_s: float, duration_s: float) -> None:
        if self.starts and start_s - self.starts[-1] > self.MISS_FACTOR * self.period_s:
            self.missed_deadlines += 1
        self.starts.append(start_s)
        self.durations.append(duration_s)
        self.ticks += 1

    def report(self) -> LoopReport:
        durations = np.asarray(self.durations) if self.durations else np.zeros(1)
        span = self.starts[-1] - self.starts[0] if len(self.starts) > 1 else 0.0
        rate = (len(self.starts) - 1) / span if span > 0 else 0.0
        return LoopReport(rate_hz=rate, tick_p50_s=float(np.percentile(durations, 50)),
                          tick_p99_s=float(np.percentile(durations, 99)), tick_max_s=float(durations.max()),
                          ticks=self.ticks, missed_deadlines=self.missed_deadlines)
