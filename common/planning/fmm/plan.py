"""FMM paths of the low-level planner (paper Sec. 7.2.2, Fig. 14(b)): `plan_path`.

The wavefront is propagated from the goal over the velocity map F of eq. (6) (``velocity_map``) with
scikit-fmm; the path is the descent of the resulting travel time T from the robot to the goal.
Because F grows with the distance to the static obstacles, the descent keeps to the middle of free
space and around dense dynamic areas.

A plan tries, in a window around start and goal (growing while the start cannot be reached in it):
the kept front of the previous plan (`front_cache.reuse`), then a corridor front (`corridor`, off by
default), then a fresh banded front (`window.window_plan`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.errors import GoalUnreachable, PlanningError
from common.grid import GridMap
from common.planning.fmm.corridor import CORRIDOR_MIN_CELLS, CORRIDOR_SHARE, corridor_mask, corridor_plan
from common.planning.fmm.front_cache import Front, FrontCache, FrontKey, Window, in_corridor, reuse, within
from common.planning.fmm.window import WindowPlan, start_cut_off, window_plan


@dataclass(frozen=True, eq=False)
class PathPlan:
    points_xy: np.ndarray  # float64 [N, 2] world points, start to goal, about one per cell
    cost_s: float  # T at the start (planning cost, see `travel_time`'s module)
    _t_box: np.ma.MaskedArray = field(repr=False)  # T on the box the FMM ran on
    _box_rc: tuple[int, int] = (0, 0)  # map (row, col) of the box's first cell
    _shape: tuple[int, int] = (0, 0)  # map shape

    @property
    def travel_time(self) -> np.ma.MaskedArray:
        """T [H, W]; masked = impassable, not reached, outside the window or beyond the band."""
        h, w = self._shape
        r0, c0 = self._box_rc
        hb, wb = self._t_box.shape
        if (r0, c0, hb, wb) == (0, 0, h, w):
            return self._t_box
        data = np.full((h, w), np.inf)
        mask = np.ones((h, w), dtype=bool)
        data[r0:r0 + hb, c0:c0 + wb] = np.ma.getdata(self._t_box)
        mask[r0:r0 + hb, c0:c0 + wb] = np.ma.getmaskarray(self._t_box)
        return np.ma.MaskedArray(data, mask=mask)


@dataclass(frozen=True, eq=False)
class _Request:
    """One `plan_path` call: what every window of it reads."""

    speed: np.ndarray
    grid: GridMap
    goal: np.ndarray  # world point
    start: np.ndarray  # world point
    goal_rc: np.ndarray  # map cell
    start_rc: np.ndarray  # map cell
    narrow: float
    order: int
    band: bool
    corridor: bool

    @property
    def banded(self) -> bool:
        """A banded front: kept for the next plan, may reuse the kept one."""
        return self.band and not self.narrow > 0

    @property
    def key(self) -> FrontKey:
        return (self.grid.shape, float(self.grid.resolution_m), (int(self.goal_rc[0]), int(self.goal_rc[1])),
                int(self.order))

    @property
    def goal_passable(self) -> bool:
        """The goal cell is on the map with speed > 0 (else no window helps)."""
        h, w = self.grid.shape
        r, c = self.goal_rc
        return bool(0 <= r < h and 0 <= c < w and self.speed[r, c] > 0)


def plan_path(
    speed: np.ndarray,
    *,
    grid: GridMap,
    goal_xy: np.ndarray | tuple[float, float],
    start_xy: np.ndarray | tuple[float, float],
    narrow: float = 0.0,
    order: int = 2,
    window_margin_m: float | None = None,
    band: bool = True,
    corridor: bool = False,
    fronts: FrontCache | None = None,
) -> PathPlan:
    """Travel time from the goal over ``speed`` and its descent from the start; ends at ``goal_xy``.

    With ``window_margin_m``, the wavefront only runs in the box around start and goal grown by
    that margin (and by half their distance); when the start is not reached inside it, the margin
    doubles until the box covers the map. The path can then not leave the box, which costs
    optimality only when the best way around an obstacle is a detour wider than the margin.
    ``band`` (default; ignored when ``narrow`` > 0) stops the front soon after it passes the robot
    (see `window_plan`) and, with ``fronts`` (the planner's `FrontCache`), reuses the previous call's
    front when the goal is the same and the speed changed only where it cannot alter what the
    descent reads (`reuse_bound`): the same path and cost as without, T masked beyond the band. Two
    shortcuts give the same result as the long way: a window whose goal component does not come
    within reach of the start (`start_cut_off`) is grown without running the FMM on it, and a banded
    front on the whole window that ran out of cells (`exhausted`) is not run again without band.

    ``corridor`` (off by default; with ``band``): a fresh front on a window of at least
    `CORRIDOR_MIN_CELLS` cells runs only in the corridor of `corridor_mask` (coarse routes within
    10 % of the coarse best) when that corridor is at most `CORRIDOR_SHARE` of what a banded front
    would flood; later calls reuse it for the new speed in the same corridor while the corridor of
    the new speed (its coarse fronts run again) lies within the old one. When the corridor
    front does not carry the descent, the window runs whole. This is the one approximation here:
    the path is the best within the corridor (docs/paper-notes.md, Sec. 7.2.2).
    """
    goal = np.asarray(goal_xy, dtype=np.float64).reshape(2)
    start = np.asarray(start_xy, dtype=np.float64).reshape(2)
    req = _Request(speed=np.asarray(speed), grid=grid, goal=goal, start=start,
                   goal_rc=grid.cells_from_points(goal[None])[0],
                   start_rc=grid.cells_from_points(start[None])[0],
                   narrow=narrow, order=order, band=band, corridor=corridor)
    fronts = fronts if fronts is not None else FrontCache()  # no planner's cache: nothing kept
    margin = None if window_margin_m is None else float(window_margin_m)
    while True:
        win = _window(req, margin)
        covers_map = win == (0, grid.shape[0], 0, grid.shape[1])
        try:
            found = _plan_in_window(req, win, fronts, covers_map=covers_map)
        except PlanningError as exc:
            # no wider window: the map is covered, or the goal cell itself has zero speed
            if covers_map or (isinstance(exc, GoalUnreachable) and not req.goal_passable):
                raise
            found = None
        if found is not None:
            return _path_plan(req, win, found)
        margin *= 2.0  # the start is not reached in this window: a wider one


def _window(req: _Request, margin: float | None) -> Window:
    """The box (map rows r0:r1, cols c0:c1) around start and goal grown by ``margin`` and by half their
    distance; the whole map without margin."""
    h, w = req.grid.shape
    if margin is None:
        return 0, h, 0, w
    span = 0.5 * float(np.hypot(*(req.start - req.goal))) + margin
    m = math.ceil(span / float(req.grid.resolution_m))
    (gr, gc), (sr, sc) = req.goal_rc, req.start_rc
    return (int(max(min(gr, sr) - m, 0)), int(min(max(gr, sr) + m + 1, h)),
            int(max(min(gc, sc) - m, 0)), int(min(max(gc, sc) + m + 1, w)))


def _plan_in_window(req: _Request, win: Window, fronts: FrontCache, *, covers_map: bool) -> WindowPlan | None:
    """(points, T on its box, box offset in the window) in the window ``win``; None when the start is
    cut off from the goal in it (a wider window may join them)."""
    r0, r1, c0, c1 = win
    # a private copy; skfmm needs a contiguous array
    sub = (np.array(req.speed, dtype=np.float64) if covers_map
           else np.ascontiguousarray(req.speed[r0:r1, c0:c1], dtype=np.float64))
    goal_w, start_w = req.goal_rc - (r0, c0), req.start_rc - (r0, c0)
    res = float(req.grid.resolution_m)
    front = fronts.matching(req.key) if req.banded else None
    big = req.corridor and req.banded and (r1 - r0) * (c1 - c0) >= CORRIDOR_MIN_CELLS
    new_corridor: np.ndarray | None = None  # the corridor of the speed now, once computed
    corridor_known = False
    if front is not None:  # 1. the kept front, where it is exact for the speed now
        old_corridor = front.corridor
        if old_corridor is not None and big:
            # a corridor front is reused only while the corridor of the speed now lies within it (it
            # then still holds every route the new corridor holds); on a window too small for a
            # corridor it is not reused: the window runs exact
            new_corridor = corridor_mask(sub, goal_w, start_w, resolution_m=res, share=CORRIDOR_SHARE)
            corridor_known = True
        if old_corridor is None or (new_corridor is not None and within(new_corridor, win, old_corridor)):
            kept_speed = sub if old_corridor is None else in_corridor(sub, win, old_corridor)
            reused = reuse(front, win, kept_speed, req.start, grid=req.grid, speed=req.speed)
            if reused is not None:
                pts, T, box, valid, _tau = reused
                fronts.keep(Front(req.key, win, kept_speed, front.box_rc, front.Td, valid, old_corridor))
                return pts, T, box
    if big and not (corridor_known and new_corridor is None):  # 2. a corridor front (later plans reuse it)
        # before the cut-off test: a corridor path proves the start is not cut off
        planned = corridor_plan(sub, goal_w, req.start, grid=req.grid, row0=r0, col0=c0, order=req.order,
                                speed=req.speed, mask=new_corridor)
        if planned is not None:
            pts, T, box, mask = planned
            fronts.keep(_front_of(req.key, win, np.where(mask, sub, 0.0), box, T, (r0, c0, mask)))
            return pts, T, box
    if (not covers_map and req.goal_passable
            and start_cut_off(sub, goal_w, req.start, grid=req.grid, row0=r0, col0=c0)):
        return None  # the run below would fail (a PlanningError): skip it
    pts, T, box = window_plan(sub, goal_w, req.start, grid=req.grid, row0=r0, col0=c0, narrow=req.narrow,
                              order=req.order, speed=req.speed, band=req.band,
                              t_hint=_t_hint(front, req.start_rc))
    if req.banded:  # 3. a fresh front
        fronts.keep(_front_of(req.key, win, sub, box, T, None))
    return pts, T, box


def _t_hint(front: Front | None, start_rc: np.ndarray) -> float | None:
    """T at the start in the kept front (same goal), a first band for the new one; None if unknown."""
    if front is None:
        return None
    hr, hc = int(start_rc[0]) - front.box_rc[0], int(start_rc[1]) - front.box_rc[1]
    if 0 <= hr < front.Td.shape[0] and 0 <= hc < front.Td.shape[1]:
        return float(front.Td[hr, hc])
    return None


def _front_of(key: FrontKey, win: Window, speed: np.ndarray, box: tuple[int, int], T: np.ma.MaskedArray,
              corridor) -> Front:
    """The front to keep: T (on its box at window offset ``box``) inf where not valid."""
    Td = np.ma.getdata(T).astype(np.float64, copy=True)
    valid = ~np.ma.getmaskarray(T) & np.isfinite(Td)
    Td[~valid] = np.inf
    return Front(key, win, speed, (int(win[0] + box[0]), int(win[2] + box[1])), Td, valid, corridor)


def _path_plan(req: _Request, win: Window, found: WindowPlan) -> PathPlan:
    """The plan from the window's result: the path ends on the goal point; the cost is T at the start."""
    pts, T, (br, bc) = found
    end_rc = req.grid.cells_from_points(pts[-1:])[0]
    if np.array_equal(end_rc, req.goal_rc):
        pts[-1] = req.goal
    else:
        pts = np.vstack([pts, req.goal[None]])
    box_r, box_c = win[0] + br, win[2] + bc
    hb, wb = T.shape
    Tm = np.ma.getmaskarray(T)
    s_rc = req.start_rc
    sr, sc = s_rc[0] - box_r, s_rc[1] - box_c
    if 0 <= sr < hb and 0 <= sc < wb and not Tm[sr, sc]:
        cost = float(T[sr, sc])
    else:
        rc = req.grid.cells_from_points(pts[1:2])[0] if pts.shape[0] > 1 else s_rc
        rr, cc = rc[0] - box_r, rc[1] - box_c
        cost = float(np.ma.getdata(T)[rr, cc]) if 0 <= rr < hb and 0 <= cc < wb else math.inf
    return PathPlan(points_xy=pts, cost_s=cost, _t_box=T, _box_rc=(box_r, box_c), _shape=req.grid.shape)
