"""What a run leaves behind besides its recording: the figure (PNG), ``summary.json`` and the printed table.

The figure has four panels over the run's time (s): hand tracking error (m, measured gripper link against the
latest target, both in ``base_link``), feedforward torque of each group as a share of its torque limit (the
largest |t_ff,j| / τ_max,j), base twist commanded against measured (odometry), and the controller's tick time
(p50 and p99 over its 1000-tick window, ms) against the control period.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from r1_wbc.control.loop import LoopReport
from r1_wbc.records.recording import TopicCensus
from r1_wbc.tasks.runner import StepResult, format_measurement

# The loop timing columns of the run's series: fields of the controller status's ``loop`` (r1_wbc_msgs/LoopStatus).
LOOP_FIELDS = ("rate_hz", "target_rate_hz", "tick_p50", "tick_p99", "tick_max", "gap_p99", "gap_max", "late_share",
               "ticks", "late_ticks", "missed_deadlines")


@dataclass
class Series:
    """Samples ``t`` (s from the run's start) and ``values`` (one row per sample)."""

    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    values: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @staticmethod
    def of(samples: list[tuple[float, list[float]]], t0: float) -> Series:
        if not samples:
            return Series()
        return Series(np.array([s[0] for s in samples]) - t0, np.array([s[1] for s in samples], dtype=float))


@dataclass
class RunSeries:
    """The time series of a run that the figure and the summary use (see ``ros/run_data.py``)."""

    hand_error: dict[str, Series]        # arm → [position error m]
    torque_share: dict[str, Series]      # motor group → [max_j |t_ff,j| / τ_max,j]
    twist_command: Series                # [vx m/s, vy m/s, ω rad/s]
    twist_measured: Series
    loop: Series                         # LOOP_FIELDS of the controller's status, one row per status message
    control_period_s: float


def loop_summary(loop: Series) -> LoopReport | None:
    """The loop over the run from the status samples (columns :data:`LOOP_FIELDS`): rate = Δticks / Δt, late share
    = Δlate_ticks / Δticks, tick p50 the median of the windows' p50, p99 and maxima the worst window's, missed
    deadlines the increase over the run."""
    if loop.t.size < 2:
        return None
    column = {name: loop.values[:, i] for i, name in enumerate(LOOP_FIELDS)}
    ticks = column["ticks"][-1] - column["ticks"][0]
    late = column["late_ticks"][-1] - column["late_ticks"][0]
    return LoopReport(rate_hz=float(ticks / (loop.t[-1] - loop.t[0])),
                      target_rate_hz=float(column["target_rate_hz"][-1]),
                      tick_p50_s=float(np.median(column["tick_p50"])), tick_p99_s=float(column["tick_p99"].max()),
                      tick_max_s=float(column["tick_max"].max()), gap_p99_s=float(column["gap_p99"].max()),
                      gap_max_s=float(column["gap_max"].max()), late_share=float(late / ticks) if ticks else 0.0,
                      ticks=int(ticks), late_ticks=int(late),
                      missed_deadlines=int(column["missed_deadlines"][-1] - column["missed_deadlines"][0]))


def plot_run(series: RunSeries, path: Path, title: str) -> None:
    """Write the run's four-panel figure (:func:`run_figure`) to ``path`` (PNG)."""
    figure = run_figure(series, title)
    import matplotlib.pyplot as plt

    figure.savefig(path, dpi=90)
    plt.close(figure)


def run_figure(series: RunSeries, title: str):
    """The run's figure (a matplotlib ``Figure``, Agg backend): hand errors, feedforward torque shares, base twist,
    and the loop's tick compute time (p50 and p99 of each status's window, ms) against the control period."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(4, 1, figsize=(11, 12), sharex=True)
    ax = axes[0]
    for arm, s in series.hand_error.items():
        if s.t.size:
            ax.plot(s.t, s.values[:, 0] * 1000.0, label=arm)
    ax.set_ylabel("hand error (mm)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_title("hand tracking error: measured gripper link against the latest target (base_link)")
    ax = axes[1]
    for group, s in series.torque_share.items():
        if s.t.size:
            ax.plot(s.t, s.values[:, 0] * 100.0, label=group)
    ax.axhline(100.0, color="red", linestyle="--", label="torque limit")
    ax.set_ylabel("|t_ff| / limit (%)")
    ax.set_ylim(0.0, 110.0)
    ax.set_title("feedforward torque: the largest share of a joint's limit in each group")
    ax = axes[2]
    for i, (name, color) in enumerate((("vx (m/s)", "C0"), ("vy (m/s)", "C1"), ("ω (rad/s)", "C2"))):
        if series.twist_command.t.size:
            ax.step(series.twist_command.t, series.twist_command.values[:, i], where="post", color=color,
                    linestyle="--", label=f"{name} commanded")
        if series.twist_measured.t.size:
            ax.plot(series.twist_measured.t, series.twist_measured.values[:, i], color=color,
                    label=f"{name} measured")
    ax.set_ylabel("base twist")
    ax.set_title("base velocity: commanded (dashed) against odometry (solid)")
    ax = axes[3]
    if series.loop.t.size:
        for name in ("tick_p50", "tick_p99"):
            ax.plot(series.loop.t, series.loop.values[:, LOOP_FIELDS.index(name)] * 1000.0,
                    label=name.replace("_", " "))
    ax.axhline(series.control_period_s * 1000.0, color="red", linestyle="--", label="control period")
    ax.set_ylabel("tick time (ms)")
    ax.set_xlabel("time since the run started (s)")
    ax.set_title("controller tick compute time (1000-tick window)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=7, ncols=3)
    figure.suptitle(title)
    figure.tight_layout()
    return figure


def write_summary(path: Path, task_name: str, task_file: str, results: list[StepResult], total_steps: int,
                  wall_s: float, loop: LoopReport | None, topics: dict[str, TopicCensus],
                  files: dict[str, str], outcome: str) -> dict:
    """Write ``summary.json`` and return what it holds."""
    summary = {
        "task": task_name, "task_file": task_file, "outcome": outcome,
        "passed": outcome == "passed", "steps_total": total_steps,
        "steps": [r.as_dict() for r in results], "wall_time_s": wall_s,
        "loop": loop.as_dict() if loop is not None else None,
        "recording": {topic: {"type": c.type_name, "messages": c.messages, "rate_hz": c.rate_hz}
                      for topic, c in topics.items()},
        "files": files,
    }
    path.write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def summary_table(results: list[StepResult], steps: list[str], loop: LoopReport | None,
                  control_rate_hz: float, recorded: bool = True) -> str:
    """The table printed at the end of a run: each step (passed, final error, time), then the loop's timing (from
    the recorded status; ``recorded`` False: the run was not recorded, so there is none to read)."""
    rows = [("#", "step", "result", "final error", "time (s)")]
    for result in results:
        rows.append((str(result.index), result.label, "passed" if result.passed else "FAILED",
                     format_measurement(result.measurement).split(", ")[0] if result.measurement else "-",
                     f"{result.duration_s:.1f}"))
    for index, label in enumerate(steps[len(results):], start=len(results) + 1):
        rows.append((str(index), label, "not run", "-", "-"))
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    lines = ["  ".join(cell.ljust(widths[i]) for i, cell in enumerate(row)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for result in results:
        if result.message or result.notes:
            remarks = "; ".join(r for r in [result.message, *result.notes] if r)
            lines.append(f"step {result.index} ({result.label}): {remarks}")
    if loop is not None:
        lines.append(f"controller loop: {loop.rate_hz:.1f} Hz achieved of {control_rate_hz:g} Hz, "
                     f"{loop.late_share:.2%} of ticks late (> 1.5 periods after the one before), "
                     f"gap max {loop.gap_max_s * 1000:.1f} ms; tick p50 {loop.tick_p50_s * 1000:.2f} ms, "
                     f"p99 {loop.tick_p99_s * 1000:.2f} ms (worst window), max {loop.tick_max_s * 1000:.2f} ms; "
                     f"{loop.missed_deadlines} missed deadlines in {loop.ticks} ticks")
    else:
        lines.append(f"controller loop: {'no status received' if recorded else 'not measured (--no-record)'}")
    return "\n".join(lines)
