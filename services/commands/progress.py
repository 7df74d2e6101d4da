"""Progress lines on stderr for the long commands.

- `MissionProgress` (`mada mission`, `mada up`): simulated time, monitored share, rate, ETA. On a
  terminal the line is redrawn in place (at most 4 times a second); elsewhere (a log file, CI) one
  line is written every 10 % of the mission. The ETA is the simulated time left at the rate so far
  (an upper bound: a mission may end early, complete, stuck or in a collision).
- `RunsProgress` (`mada sweep`, `mada bench`): runs done / failed / remaining out of a known total,
  the rate in runs per hour and an ETA. On a terminal the line is redrawn in place (and every few
  seconds while nothing finishes, so that elapsed time moves); elsewhere one line per finished run
  and nothing in between.
"""

from __future__ import annotations

import math
import statistics
import sys
import threading
import time
from collections.abc import Sequence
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


# -- runs of a sweep or a bench -------------------------------------------------------------------
def clock(seconds: float) -> str:
    """h:mm:ss."""
    s = max(0, round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def format_runs_progress(
    *, name: str, done: int, total: int, failed: int, skipped: int, elapsed_s: float,
    durations_s: Sequence[float], slots: int, unit: str = "runs",
) -> str:
    """One line: done/total (resumed), failed, remaining, the rate, elapsed, ETA.

    The rate is in ``unit`` per hour, or per minute from 60 an hour on.

    ``done`` counts the resumed runs (``skipped``) too; the rate is of the runs finished since the
    start (``done - skipped`` over ``elapsed_s``). ETA = median run time x ceil(remaining / slots):
    the runs left in rounds of ``slots`` parallel runs (jobs, or the cluster's worker threads).
    """
    remaining = total - done
    ran = done - skipped
    if remaining <= 0:
        eta = clock(0)
    elif durations_s:
        eta = clock(statistics.median(durations_s) * math.ceil(remaining / max(slots, 1)))
    else:
        eta = "?"
    rate = f"? {unit}/h"
    if ran and elapsed_s >= 1:
        per_h = 3600 * ran / elapsed_s
        value, per = (per_h, "h") if per_h < 60 else (per_h / 60, "min")
        rate = f"{value:.1f} {unit}/{per}" if value < 100 else f"{value:.0f} {unit}/{per}"
    resumed = f" ({skipped} resumed)" if skipped else ""
    return (f"{name}: {done}/{total} done{resumed} · {failed} failed · {remaining} remaining · {rate} · "
            f"elapsed {clock(elapsed_s)} · ETA {eta}")


class RunsProgress:
    """Counts finished runs out of ``total``; `finished` after each, `tick` while waiting, `close`.

    ``stream=None`` is quiet. ``interactive`` (default: the stream is a terminal) redraws one line;
    otherwise each finished run writes one line ending with ``note`` (the run's id and outcome).
    ``current`` (what runs now) ends a terminal's line. Safe to call from two threads (`Ticker`).
    """

    def __init__(self, name: str, total: int, *, skipped: int = 0, slots: int = 1,
                 stream: TextIO | None = None, interactive: bool | None = None,
                 redraw_s: float = 5.0, unit: str = "runs") -> None:
        self.name, self.total, self.skipped, self.slots, self.unit = name, total, skipped, slots, unit
        self.stream = stream
        self.interactive = bool(stream is not None and (stream.isatty() if interactive is None
                                                        else interactive))
        self.redraw_s = redraw_s
        self.done, self.failed = skipped, 0
        self.durations_s: list[float] = []
        self.current = ""
        self._t0 = time.monotonic()
        self._last_draw = -math.inf
        self._width = 0
        self._lock = threading.Lock()

    def line(self) -> str:
        return format_runs_progress(
            name=self.name, done=self.done, total=self.total, failed=self.failed, skipped=self.skipped,
            elapsed_s=time.monotonic() - self._t0, durations_s=self.durations_s, slots=self.slots,
            unit=self.unit,
        )

    def print_above(self, text: str, out: TextIO | None = None) -> None:
        """Print ``text`` (to ``out``, default stdout) as a line of its own above a terminal's line."""
        out = out if out is not None else sys.stdout
        with self._lock:
            if self.interactive:
                self._write_unlocked("\r" + " " * self._width + "\r")
            out.write(text + "\n")
            out.flush()
            if self.interactive:
                self._redraw_unlocked()

    def start(self) -> None:
        """The first line (a terminal), or one line saying what is to be done (elsewhere)."""
        if self.interactive:
            self._redraw()
        elif self.stream is not None:
            self._write(self.line() + "\n")

    def finished(self, *, ok: bool, duration_s: float | None = None, note: str = "") -> None:
        self.done += 1
        self.failed += not ok
        if duration_s is not None:
            self.durations_s.append(float(duration_s))
        if self.interactive:
            self._redraw()
        elif self.stream is not None:
            self._write(self.line() + (f" · {note}" if note else "") + "\n")

    def tick(self) -> None:
        """While waiting: a terminal's line is redrawn every ``redraw_s``; nothing elsewhere."""
        if self.interactive and time.monotonic() - self._last_draw >= self.redraw_s:
            self._redraw()

    def close(self) -> None:
        if self.interactive:
            self._redraw()
            self._write("\n")

    def _redraw(self) -> None:
        with self._lock:
            self._redraw_unlocked()

    def _redraw_unlocked(self) -> None:
        self._last_draw = time.monotonic()
        text = self.line() + (f" · now: {self.current}" if self.current else "")
        self._width = max(self._width, len(text))
        self._write_unlocked("\r" + text.ljust(self._width))

    def _write(self, text: str) -> None:
        with self._lock:
            self._write_unlocked(text)

    def _write_unlocked(self, text: str) -> None:
        assert self.stream is not None
        self.stream.write(text)
        self.stream.flush()


class Ticker:
    """``with Ticker(progress):`` redraws a terminal's line every ``period_s`` from a thread, for
    work that blocks for minutes between two `RunsProgress.finished` (a bench stage)."""

    def __init__(self, progress: RunsProgress, period_s: float = 1.0) -> None:
        self.progress, self.period_s = progress, period_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Ticker:
        if self.progress.interactive:
            self._thread = threading.Thread(target=self._run, name="progress-ticker", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.progress.tick()
