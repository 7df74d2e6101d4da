"""The coarse corridor of fresh fronts on big windows (Sec. 7.2.2; the one approximation of the
low-level planner, off by default: ``MissionConfig.fmm_corridor``, docs/paper-notes.md).

A fresh front on a window of at least `CORRIDOR_MIN_CELLS` cells runs only in the corridor of
`corridor_mask` (coarse routes within 10 % of the coarse best) when that corridor is at most
`CORRIDOR_SHARE` of what a banded front would flood. The path is then the best within the corridor.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from common.cells import EIGHT_CONNECTED
from common.errors import PlanningError
from common.grid import GridMap
from common.planning.fmm.travel_time import travel_time
from common.planning.fmm.window import BAND_SLACK, window_plan

CORRIDOR_MIN_CELLS = 40_000  # a fresh front on a window at least this big may run in a corridor
_CORRIDOR_BLOCK = 4  # coarse cells of 4 x 4 plan cells (0.2 m on a 0.05 m map)
_CORRIDOR_SLACK = 0.1  # coarse cells on some coarse route at most 10 % above the coarse best
_CORRIDOR_GROW = 1  # coarse cells added around the corridor
CORRIDOR_SHARE = 0.5  # ... when it holds at most this share of the cells a banded front would flood

CorridorPlan = tuple[np.ndarray, np.ma.MaskedArray, tuple[int, int], np.ndarray]  # + the corridor mask


def corridor_mask(F: np.ndarray, src: np.ndarray, start_rc: np.ndarray, *, resolution_m: float,
                  block: int = _CORRIDOR_BLOCK, slack: float = _CORRIDOR_SLACK, grow: int = _CORRIDOR_GROW,
                  share: float = math.inf) -> np.ndarray | None:
    """Bool mask on ``F``: the cells of every coarse route from ``src`` to ``start_rc`` (cells of F)
    at most ``1 + slack`` times the best; None when the coarse front does not reach the start, or
    when the corridor holds more than ``share`` of the coarse cells a front from the goal floods
    before it reaches the start (what a banded run on the window costs, `window.window_plan`).

    Coarse cells are ``block`` x ``block`` cells of F with their mean speed (a wall's cells count as
    0, so a coarse cell is passable when any of its cells is: no passage closes; a wall thinner than
    a coarse cell may open, and then the fine front in the corridor misses the start and
    `plan.plan_path` runs the whole window; C-space walls are the wall plus the robot radius on each
    side, 8 cells and more at 0.05 m). A coarse cell is in when T from the goal plus T from the
    start is within the slack of the best (two coarse FMMs), and the set is grown by ``grow``
    coarse cells.
    """
    h, w = F.shape
    k = int(block)
    hc, wc = -(-h // k), -(-w // k)
    pad = np.zeros((hc * k, wc * k))
    pad[:h, :w] = F
    coarse = pad.reshape(hc, k, wc, k).mean(axis=(1, 3))
    gb = (int(src[0]) // k, int(src[1]) // k)
    sb = (int(start_rc[0]) // k, int(start_rc[1]) // k)
    if not (0 <= sb[0] < hc and 0 <= sb[1] < wc):
        return None
    res = k * float(resolution_m)
    try:
        tg = travel_time(coarse, gb, resolution_m=res)
        if np.ma.getmaskarray(tg)[sb]:
            return None
        best = float(tg[sb])
        flood = int(np.count_nonzero(np.ma.getdata(tg)[~np.ma.getmaskarray(tg)] <= BAND_SLACK * best))
        # the band: past the limit below (ts at its source is about half a cell at the start's speed)
        reach = (1.0 + slack) * best + res / float(coarse[sb]) + res / float(coarse.max())
        ts = travel_time(coarse, sb, resolution_m=res, narrow=reach)
    except PlanningError:
        return None
    # T is about half a coarse cell at each source (skfmm starts the front at the cell's edge): the
    # sum counts both, so a cell of the best route has tg + ts = best + ts at the start
    total = np.ma.getdata(tg) + np.ma.getdata(ts)
    limit = (1.0 + slack) * best + float(tg[gb]) + float(ts[sb])
    inside = ~np.ma.getmaskarray(tg) & ~np.ma.getmaskarray(ts) & (total <= limit)
    if grow > 0:
        inside = ndimage.binary_dilation(inside, structure=EIGHT_CONNECTED, iterations=int(grow))
    if not inside.any() or np.count_nonzero(inside) > share * flood:
        return None
    return np.repeat(np.repeat(inside, k, axis=0), k, axis=1)[:h, :w]


def corridor_plan(F: np.ndarray, src: np.ndarray, start: np.ndarray, *, grid: GridMap, row0: int, col0: int,
                   order: int, speed: np.ndarray, mask: np.ndarray | None = None) -> CorridorPlan | None:
    """`window.window_plan` on the window with the speed kept only in its corridor, and the corridor (bool,
    the window's shape; ``mask`` when given, else `corridor_mask`); None when the corridor is not
    found or its front does not carry the descent (the caller then runs the whole window)."""
    if mask is None:
        s_rc = grid.cells_from_points(start[None])[0] - (row0, col0)
        mask = corridor_mask(F, src, s_rc, resolution_m=float(grid.resolution_m), share=CORRIDOR_SHARE)
    if mask is None:
        return None
    # the FMM on the corridor's bounding box only (the same T: every cell outside has speed 0)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    sub = np.where(mask[r0:r1, c0:c1], F[r0:r1, c0:c1], 0.0)
    try:
        pts, T, (br, bc) = window_plan(sub, src - (r0, c0), start, grid=grid, row0=row0 + r0, col0=col0 + c0,
                                        narrow=0.0, order=order, speed=speed, band=False)
    except PlanningError:
        return None
    return pts, T, (br + r0, bc + c0), mask

