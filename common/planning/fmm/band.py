"""A narrow band that grows: the one banded travel-time loop of the planners (Sec. 7.1, 7.2.2).

A cell with T < t lies at most t * max(F) metres from the source, so an FMM with ``narrow = t`` on the
box of that radius around the source is exact for every cell it reaches. A caller starts with a
band and judges each run: either the run answers its question (the answer is returned) or it asks
for a wider band (`Widen`). The three callers differ in their question, so each brings its own
schedule and judge:

- the low-level path (`window.window_plan`): the descent read no cell the band left out;
- D_r of the high-level planner (`goal_geometry.travel_time_at`): some candidate is reached;
- D_r of Greedy (`baselines._nearest_by_travel_time`): the nearest candidate is below the box
  border's least T (its box grows with a mean speed, not the maximum, hence the border bound).

A band t <= 0 means no band: the whole map. A box covering at least ``whole_share`` of the map runs
on the whole map, without band when the request says so.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from common.planning.fmm.travel_time import SourceAt, travel_time

Box = tuple[int, int, int, int]  # rows r0:r1, columns c0:c1 of the map
Answer = TypeVar("Answer")


@dataclass(frozen=True)
class BandSchedule:
    """How a band t becomes a box: radius ``ceil(reach * t * speed_bound / resolution) + pad_cells``."""

    reach: float  # box radius per band, in units of t * speed_bound (1.0 = exact with the max speed)
    speed_bound: float  # the speed the box radius assumes, F units
    pad_cells: int  # cells added to the radius
    whole_share: float  # a box with at least this share of the map's cells is the whole map, fraction


@dataclass(frozen=True)
class Widen:
    """A request for a run: band ``t`` (<= 0: none); on the whole map without band if ``exact_on_whole``."""

    t: float
    exact_on_whole: bool = False


@dataclass(frozen=True, eq=False)
class BandRun:
    """One banded FMM run on ``box``: T there, its raw values and where they are valid."""

    box: Box
    t: float  # the band used (0 = none)
    whole: bool  # the box is the whole map
    T: np.ma.MaskedArray  # on the box
    Td: np.ndarray  # T's data, float64 (meaningful only where ``valid``)
    valid: np.ndarray  # bool: reached and finite

    def t_or_inf(self) -> np.ndarray:
        """T on the box, inf where not valid."""
        return np.where(self.valid, self.Td, np.inf)


def box_of(center_rc, t: float, shape: tuple[int, int], *, resolution_m: float,
           schedule: BandSchedule) -> Box:
    """The box of band ``t`` around ``center_rc`` (the whole map when t <= 0), clipped to the map."""
    h, w = shape
    rad = (math.ceil(schedule.reach * t * schedule.speed_bound / resolution_m) + schedule.pad_cells
           if t > 0 else max(h, w))
    return (max(0, center_rc[0] - rad), min(h, center_rc[0] + rad + 1),
            max(0, center_rc[1] - rad), min(w, center_rc[1] + rad + 1))


def grow_band(
    speed: np.ndarray,
    source_rc: np.ndarray | tuple[int, int],
    *,
    resolution_m: float,
    schedule: BandSchedule,
    first: Widen,
    judge: Callable[[BandRun], Answer | Widen],
    order: int = 2,
    source_at: SourceAt = "edge",
) -> Answer:
    """Banded FMM runs from ``source_rc`` (one cell) over ``speed`` until ``judge`` answers.

    Each run is `travel_time` on the box of the requested band (a private contiguous copy of the
    speed there: skfmm misreads non-contiguous views) with that band; ``judge`` returns its answer
    or the next `Widen`.
    """
    h, w = speed.shape
    whole_box = (0, h, 0, w)
    src = (source_rc[0], source_rc[1])
    request = first
    while True:
        t = request.t
        box = box_of(src, t, (h, w), resolution_m=resolution_m, schedule=schedule)
        whole = (box[1] - box[0]) * (box[3] - box[2]) >= schedule.whole_share * h * w
        if whole:
            box = whole_box
            if request.exact_on_whole:
                t = 0.0
        r0, r1, c0, c1 = box
        sub = speed if box == whole_box else np.ascontiguousarray(speed[r0:r1, c0:c1])
        T = travel_time(sub, np.asarray(source_rc) - (r0, c0), resolution_m=resolution_m, narrow=t,
                        order=order, source_at=source_at)
        Td = np.ma.getdata(T).astype(np.float64, copy=False)
        run = BandRun(box=box, t=t, whole=whole, T=T, Td=Td, valid=~np.ma.getmaskarray(T) & np.isfinite(Td))
        verdict = judge(run)
        if not isinstance(verdict, Widen):
            return verdict
        request = verdict
