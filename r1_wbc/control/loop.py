"""The control loop's clock: a tick at absolute deadlines in a thread of its own, and its timing.

:class:`DeadlineLoop` calls ``tick(now, period)`` at ``t0 + k·T`` (s, monotonic clock), whatever callbacks do in
other threads. ``period`` is the real time since the previous tick's start, which the core advances its plans by:
a late tick catches up on the plan instead of stretching it. A deadline that has passed by a whole period or more is
counted as missed and skipped, never made up by a burst of ticks.

:class:`LoopTiming` keeps the latest window of tick start times and compute times.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

LATE_FACTOR = 1.5  # a gap between tick starts longer than this many periods makes the later tick "late"


@dataclass(frozen=True)
class LoopReport:
    """What :class:`LoopTiming` measured over its window (times in s; counts since start).

    ``rate_hz`` = (ticks in the window − 1) / (time between the window's first and last tick start);
    ``tick_*``: compute time of a tick; ``gap_*``: time between consecutive tick starts; ``late_share``: share of
    the window's gaps longer than ``LATE_FACTOR`` periods; ``late_ticks`` and ``missed_deadlines``: late ticks and
    deadlines skipped since start.
    """

    rate_hz: float
    target_rate_hz: float
    tick_p50_s: float
    tick_p99_s: float
    tick_max_s: float
    gap_p99_s: float
    gap_max_s: float
    late_share: float
    ticks: int
    late_ticks: int
    missed_deadlines: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


class LoopTiming:
    """Start times (s, monotonic) and compute times (s) of the latest ``window`` ticks of a loop of ``period_s``."""

    def __init__(self, period_s: float, window: int = 1000) -> None:
        self.period_s = period_s
        self.starts: deque[float] = deque(maxlen=window)
        self.durations: deque[float] = deque(maxlen=window)
        self.ticks = 0
        self.late_ticks = 0
        self.missed_deadlines = 0

    def record(self, start_s: float, duration_s: float) -> None:
        if self.starts and start_s - self.starts[-1] > LATE_FACTOR * self.period_s:
            self.late_ticks += 1
        self.starts.append(start_s)
        self.durations.append(duration_s)
        self.ticks += 1

    def missed(self, count: int) -> None:
        self.missed_deadlines += count

    def report(self) -> LoopReport:
        durations = np.fromiter(self.durations, float, len(self.durations)) if self.durations else np.zeros(1)
        starts = np.fromiter(self.starts, float, len(self.starts))
        gaps = np.diff(starts) if len(starts) > 1 else np.zeros(1)
        span = starts[-1] - starts[0] if len(starts) > 1 else 0.0
        tick_p50, tick_p99 = np.percentile(durations, (50, 99))
        return LoopReport(rate_hz=(len(starts) - 1) / span if span > 0 else 0.0, target_rate_hz=1.0 / self.period_s,
                          tick_p50_s=float(tick_p50), tick_p99_s=float(tick_p99), tick_max_s=float(durations.max()),
                          gap_p99_s=float(np.percentile(gaps, 99)), gap_max_s=float(gaps.max()),
                          late_share=float(np.mean(gaps > LATE_FACTOR * self.period_s)) if len(starts) > 1 else 0.0,
                          ticks=self.ticks, late_ticks=self.late_ticks, missed_deadlines=self.missed_deadlines)


class DeadlineLoop:
    """Runs ``tick(now, period)`` every ``period_s`` seconds at absolute deadlines, in a thread named ``name``.

    ``now`` is the tick's start (s, ``time.monotonic``), ``period`` the time since the previous tick's start
    (the first tick: ``period_s``). An exception in ``tick`` goes to ``on_error`` and the loop goes on with the
    next deadline (a controller that stops ticking leaves the robot on its last command)."""

    def __init__(self, period_s: float, tick: Callable[[float, float], None],
                 on_error: Callable[[BaseException], None], name: str = "r1_wbc_control",
                 realtime_priority: int = 0) -> None:
        if not period_s > 0.0:
            raise ValueError(f"loop period {period_s} s must be > 0")
        self.period_s = period_s
        self.realtime_priority = realtime_priority
        self.scheduling = "not started"  # what the thread got: "SCHED_FIFO priority N", or why not
        self.tick = tick
        self.on_error = on_error
        self.timing = LoopTiming(period_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop after the tick in progress (if any); waits up to ``timeout_s``."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=timeout_s)

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stop.is_set()

    def _schedule(self) -> None:
        """This thread at ``SCHED_FIFO`` with ``realtime_priority``, where the OS permits it (Linux: root, or
        CAP_SYS_NICE, or an rtprio limit): it then preempts the process's other threads and the other processes
        when a deadline comes. Refused, the loop runs on normal scheduling (and :attr:`scheduling` says why)."""
        if self.realtime_priority <= 0:
            self.scheduling = "normal scheduling (realtime_priority 0)"
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.realtime_priority))
            self.scheduling = f"SCHED_FIFO priority {self.realtime_priority}"
        except (OSError, AttributeError) as exc:  # no permission, or not Linux
            self.scheduling = f"normal scheduling (SCHED_FIFO refused: {exc})"

    def _run(self) -> None:
        self._schedule()
        period = self.period_s
        deadline = time.monotonic()
        previous: float | None = None
        while not self._stop.is_set():
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)  # clock_nanosleep on CLOCK_MONOTONIC (Python >= 3.11)
                now = time.monotonic()
            behind = now - deadline
            if behind >= period:  # whole periods passed without a tick: count them, do not make them up
                skipped = int(behind // period)
                self.timing.missed(skipped)
                deadline += skipped * period
            start = time.perf_counter()
            try:
                self.tick(now, period if previous is None else now - previous)
            except Exception as exc:  # noqa: BLE001 - the loop must outlive a failing tick
                self.on_error(exc)
            self.timing.record(now, time.perf_counter() - start)
            previous = now
            deadline += period
