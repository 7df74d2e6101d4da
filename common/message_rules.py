"""Checks of a decoded message against the mission it belongs to (issue 18).

``common.messages.decode`` checks a payload alone: types, shapes, finiteness and the count bounds
of each message type. What it cannot know is the mission: the grid the indices point into, the
step a lockstep service is at, the newest stamp it has processed. This module holds those rules;
the services apply them on the delivering thread (``Node.queue(..., check=...)``), so a message
that breaks one is counted and logged like a malformed payload and never reaches a stage:

- **indices within the map**: ``ObservedDelta`` flat indices below ``H * W`` (and counts at most
  ``H * W``); ``DynamicAreas`` cells with ``0 <= row < H``, ``0 <= col < W`` and at most ``H * W``
  cells in all;
- **steps within a window** (``StepWindow``, used by ``services.runtime.lockstep.StepJoiner``): a lockstep
  service processes the steps of the simulator one after the other, so once it has processed step
  k it takes k + 1 next, answers k - keep .. k again from its cache, and refuses anything else; no
  step is ever above the mission's last step (``max_time_s / dt_s``);
- **stamps monotonic per source** (``StampGuard``): a stamp not newer than the last processed one
  is stale; in real time a stamp more than ``future_s`` ahead of the wall-clock time elapsed since
  the last one is from the future. Either is refused; so one stray message holds a stage for at
  most ``future_s``.

Pure module (numpy only): no zenoh, no clocks but the one passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common import messages as m

FUTURE_S = 1.0  # real time: a stamp may run ahead of the wall clock since the last one by this much, s


def check_observed(delta: m.ObservedDelta, shape: tuple[int, int]) -> None:
    """Raise ``MessageError`` unless every index of ``delta`` lies in a grid of ``shape``."""
    n = int(shape[0]) * int(shape[1])
    for name in ("cells_flat", "discarded_flat"):
        arr = getattr(delta, name)
        if arr.size and int(arr.max()) >= n:
            raise m.MessageError(f"ObservedDelta.{name} holds index {int(arr.max())}, outside the "
                                 f"{shape[0]} x {shape[1]} map")
    if delta.observed_count > n or delta.target_count > n:
        raise m.MessageError(f"ObservedDelta counts ({delta.observed_count}, {delta.target_count}) exceed "
                             f"the {n} cells of the map")


def check_areas(areas: m.DynamicAreas, shape: tuple[int, int]) -> None:
    """Raise ``MessageError`` unless every area cell lies in a grid of ``shape``."""
    h, w = int(shape[0]), int(shape[1])
    total = 0
    for i, cells in enumerate(areas.cells):
        total += len(cells)
        if total > h * w:
            raise m.MessageError(f"DynamicAreas.cells hold more than the {h * w} cells of the map")
        if len(cells) and (int(cells[:, 0].max()) >= h or int(cells[:, 1].max()) >= w):
            raise m.MessageError(f"DynamicAreas.cells[{i}] holds a cell outside the {h} x {w} map")
    counts = areas.area_cells
    if counts.size and int(counts.max()) > h * w:
        raise m.MessageError(f"DynamicAreas.area_cells exceeds the {h * w} cells of the map")


def max_step(max_time_s: float, dt_s: float) -> int:
    """The last step a mission of ``max_time_s`` at ``dt_s`` per step can reach (with slack)."""
    return math.ceil(max_time_s / dt_s) + 2


@dataclass
class StepWindow:
    """The steps a lockstep service accepts, given the last one it processed.

    ``last`` is -1 before the first step: then any step up to ``max_step`` may be the first (a
    late joiner starts at the step the simulator is on). After that only ``last + 1`` is new;
    ``last - keep .. last`` are repeats (answered from the cache); anything else is refused.
    """

    max_step: int  # no step of the mission is above this
    keep: int = 64  # repeats this far back are still answered
    last: int = -1  # the last step processed

    def why_not(self, step: int) -> str | None:
        """None if ``step`` is acceptable now, else the reason (one phrase)."""
        if step > self.max_step:
            return f"step {step} is beyond the mission's last step {self.max_step}"
        if self.last < 0:
            return None
        if step > self.last + 1:
            return f"step {step} is ahead of the next step {self.last + 1}"
        if step < self.last - self.keep:
            return f"step {step} is stale (the last step processed is {self.last})"
        return None


class StampGuard:
    """Stamps monotonic per source: refuse a stamp not newer than the last accepted one, and (with
    ``future_s``) one that runs ahead of the wall clock since the last accepted one."""

    def __init__(self, *, future_s: float | None = None) -> None:
        if future_s is not None and not (math.isfinite(future_s) and future_s > 0):
            raise ValueError(f"future_s must be a positive number, got {future_s!r}")
        self._future_s = future_s
        self._stamp = -math.inf
        self._wall = -math.inf

    @property
    def last_stamp(self) -> float:
        return self._stamp

    def why_not(self, stamp_s: float, wall_s: float) -> str | None:
        """None if ``stamp_s`` may be processed at wall-clock time ``wall_s``, else the reason."""
        if not stamp_s > self._stamp:
            return f"stamp {stamp_s:.3f} s is not newer than the last one processed ({self._stamp:.3f} s)"
        if self._future_s is not None and math.isfinite(self._stamp):
            ahead = stamp_s - self._stamp - max(0.0, wall_s - self._wall)
            if ahead > self._future_s:
                return f"stamp {stamp_s:.3f} s runs {ahead:.3f} s ahead of the clock"
        return None

    def accept(self, stamp_s: float, wall_s: float) -> None:
        self._stamp, self._wall = float(stamp_s), float(wall_s)
