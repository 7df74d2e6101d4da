"""A progress line for long missions on stderr: simulated time, monitored share, rate, ETA.

On a terminal the line is redrawn in place (at most 4 times a second); elsewhere (a log file, CI)
one line is written every 10 % of the mission. The ETA is the simulated time left at the rate so
far (an upper bound: a mission may end early, complete, stuck or in a collision).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def format_progress(*, sim_s: float, max_s: float, monitored: float, wall_s: float, label: str = "") -> str:
    rate = sim_s / wall_s if wall_s >= 0.5 else 0.0  # too early to tell below half a second
    eta = (max_s - sim_s) / rate if rate > 0 else float("nan")
    share = min(1.0, sim_s / max_s) if max_s > 0 else 0.0
    eta_text = "?" if eta != eta else _duration(eta)
    head = f"{label}: " if label else ""
    return (
        f"{head}{sim_s:6.1f} / {max_s:.0f} s simulated ({100 * share:3.0f} %) · monitored "
        f"{100 * monitored:5.1f} % · {f'{rate:5.1f}x' if rate > 0 else '    ?x'} real time · ETA {eta_text}"
    )


def _duration(s: float) -> str:
    s = max(0.0, s)
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


class MissionProgress:
    """Call `update` with each step's simulated time and monitored share, `close` at the end."""

    def __init__(self, max_s: float, *, label: str = "mission", stream: TextIO | None = None,
                 interactive: bool | None = None) -> None:
        self.max_s = float(max_s)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.interactive = self.stream.isatty() if interactive is None else interactive
        self._t0 = time.monotonic()
        self._last_draw = -1.0
        self._last_tenth = -1
        self._width = 0
        self._drawn = False
        self.sim_s = 0.0
        self.monitored = 0.0

    def restart(self) -> None:
        self._t0 = time.monotonic()

    def update(self, sim_s: float, monitored: float) -> None:
        self.sim_s, self.monitored = float(sim_s), float(monitored)
        now = time.monotonic()
        if self.interactive:
            if now - self._last_draw >= 0.25:
                self._last_draw = now
                self._draw("\r", "")
        else:
            tenth = int(10 * self.sim_s / self.max_s) if self.max_s > 0 else 0
            if tenth > self._last_tenth:
                self._last_tenth = tenth
                self._draw("", "\n")

    def _draw(self, start: str, end: str) -> None:
        line = format_progress(sim_s=self.sim_s, max_s=self.max_s, monitored=self.monitored,
                               wall_s=time.monotonic() - self._t0, label=self.label)
        self._width = max(self._width, len(line))
        self.stream.write(start + line.ljust(self._width if start else 0) + end)
        self.stream.flush()
        self._drawn = True

    def close(self, end_line: str | None = None) -> None:
        """Finish the line (a terminal's redrawn line ends with a newline), then ``end_line``."""
        if self.interactive and self._drawn:
            self._draw("\r", "\n")
        if end_line:
            self.stream.write(end_line + "\n")
        self.stream.flush()


class ProgressObserver:
    """A `MissionObserver` of the in-process runner that drives a `MissionProgress`."""

    def __init__(self, progress: MissionProgress) -> None:
        self.progress = progress

    def on_setup(self, setup, mission_id: str) -> None:
        self.progress.label = f"mission {mission_id}"
        self.progress.restart()  # the rate is of the mission, not of its offline set-up

    def on_step(self, record) -> None:
        self.progress.update(record.sensed.pose.stamp_s, record.planner.status.monitored_ratio)

    def on_end(self, summary: dict, side) -> None:
        self.progress.update(summary["mission_time_s"], summary["monitored_ratio"])
        self.progress.close(end_line(summary))


def end_line(summary: dict) -> str:
    """One line that says how the mission ended, in words."""
    reason = summary.get("end_reason")
    words = {
        "complete": "complete: every reachable free cell was observed or given up",
        "collision": "ended in a collision with a person",
        "timeout": "reached its time limit",
        "stuck": "stopped: the robot made no progress",
    }.get(reason, f"ended: {reason}")
    t, share, wall = (summary.get(k) or 0.0 for k in ("mission_time_s", "monitored_ratio", "wall_time_s"))
    return f"mission {words} at {t:.1f} s, monitored {100 * share:.1f} %, wall {wall:.1f} s"
