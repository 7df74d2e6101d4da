"""The velocity map F of the low-level planner (paper Sec. 7.2.2, eq. (6), Fig. 14(a)).

F is the speed of the FMM wavefront that is propagated from the goal (``fmm_path``); 0 = impassable.

    F(x) = 0                          x on a static obstacle (not C-space) or on a dynamic obstacle disc
    F(x) = 0                          x in a dense dynamic area   (n_do_i / |A_i| > O_th)
    F(x) = n_max - n_i + 1            x in a non-dense dynamic area
    F(x) = D_so(x) + n_max + 1        x in free C-space outside every area

Choices (see the report's paper notes):
- "static obstacle" = every cell outside ``plan.cspace_free`` (the robot disc would touch a wall);
- dynamic obstacles are discs of radius ``obstacle radius + safety_factor * R`` (Sec. 8.2.3, "R or 1.5R");
- n_i counts the *obstacles* of an area (``n_obstacles``), not its occupied cells, since eq. (6) adds it
  to the metric distance D_so; n_max is the maximum over all the areas given;
- eq. (6) reads ``n_max - n_i`` for non-dense areas, which makes the most occupied non-dense area
  impassable although "non-dense areas can be crossed"; we add 1 so that every non-dense area has a
  positive speed, still below the free space (D_so > 0 on C-space);
- where areas overlap, the slower value wins (a dense area stays impassable).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.defaults import SAFETY_FACTOR
from common.errors import ConfigError


@dataclass(frozen=True)
class VelocityMapConfig:
    safety_factor: float = SAFETY_FACTOR  # dynamic obstacles inflated by safety_factor * R (Sec. 8.2.3)
    robot_radius_m: float = 0.2  # robot radius R, metres

    def __post_init__(self) -> None:
        if not (isinstance(self.safety_factor, (int, float)) and math.isfinite(self.safety_factor)
                and self.safety_factor >= 0):
            raise ConfigError(f"velocity map safety_factor must be a number >= 0, got {self.safety_factor!r}")
        if not (isinstance(self.robot_radius_m, (int, float)) and math.isfinite(self.robot_radius_m)
                and self.robot_radius_m > 0):
            raise ConfigError(
                f"velocity map robot_radius_m must be a positive number, got {self.robot_radius_m!r}"
            )


def static_speed(plan: Any) -> np.ndarray:
    """F without dynamic information: ``D_so + 1`` on C-space, 0 elsewhere (eq. (6) with no area),
    read-only (`StaticSpeeds` keeps it for a planner)."""
    return _free_speed(plan, 0)


def _free_speed(plan: Any, n_max: int) -> np.ndarray:
    """Eq. (6) outside every area, ``D_so + n_max + 1`` on C-space and 0 elsewhere (read-only)."""
    cspace = np.asarray(plan.cspace_free, dtype=bool)
    speed = np.where(cspace, np.asarray(plan.d_so_m, dtype=np.float64) + (n_max + 1.0), 0.0)
    speed.setflags(write=False)
    return speed


_FREE_KEPT = 3  # maps kept (the latest values of n_max): each is a float64 map, 6 MB on `large`; more
# entries only hold memory (n_max changes rarely, a miss costs one full-map np.where)


class StaticSpeeds:
    """The parts of eq. (6) that depend on the plan only, computed once per planner: the static speed
    and the free-space speed for the latest values of n_max (read-only arrays; a plan's arrays never
    change after it is built). A cache, so it is not part of a snapshot: a restored planner starts
    with an empty one (the same values)."""

    def __init__(self, plan: Any) -> None:
        self._plan = plan
        self._free: OrderedDict[int, np.ndarray] = OrderedDict()  # n_max -> D_so + n_max + 1

    def __reduce__(self) -> tuple:
        return (StaticSpeeds, (self._plan,))

    def static(self) -> np.ndarray:
        """`static_speed` of the plan."""
        return self.free(0)

    def free(self, n_max: int) -> np.ndarray:
        """``D_so + n_max + 1`` on C-space, 0 elsewhere."""
        key = int(n_max)
        hit = self._free.get(key)
        if hit is not None:
            self._free.move_to_end(key)
            return hit
        speed = _free_speed(self._plan, key)
        self._free[key] = speed
        while len(self._free) > _FREE_KEPT:
            self._free.popitem(last=False)
        return speed


def _disc_cells(grid: Any, centres_xy: np.ndarray, radii_m: np.ndarray) -> np.ndarray:
    """Cells (rows, cols) whose centre lies inside any disc; each disc rasterised in its bounding box.

    The cell that contains a disc centre is always included.
    """
    h, w = grid.shape
    res = float(grid.resolution_m)
    centres_g = grid.grid_from_world(centres_xy)  # (col, row) in cells
    rows_out: list[np.ndarray] = []
    cols_out: list[np.ndarray] = []
    for (gc, gr), rad in zip(centres_g, radii_m / res, strict=True):  # loop over obstacles, not cells
        r0, r1 = max(math.floor(gr - rad), 0), min(math.ceil(gr + rad) + 1, h)
        c0, c1 = max(math.floor(gc - rad), 0), min(math.ceil(gc + rad) + 1, w)
        if r0 < r1 and c0 < c1:
            rr, cc = np.mgrid[r0:r1, c0:c1]
            inside = (rr + 0.5 - gr) ** 2 + (cc + 0.5 - gc) ** 2 <= rad * rad
            inside |= (rr == math.floor(gr)) & (cc == math.floor(gc))
            rows_out.append(rr[inside])
            cols_out.append(cc[inside])
    if not rows_out:
        return np.zeros((2, 0), dtype=np.intp)
    return np.stack([np.concatenate(rows_out), np.concatenate(cols_out)])


def velocity_map(
    plan: Any,
    *,
    areas: Iterable[Any] = (),
    obstacles_xy: np.ndarray | Sequence[Sequence[float]] = (),
    obstacle_radii_m: np.ndarray | Sequence[float] = (),
    cfg: VelocityMapConfig = VelocityMapConfig(),
    speeds: StaticSpeeds | None = None,
) -> np.ndarray:
    """Eq. (6): the wavefront speed F, float64 [H, W], 0 = impassable.

    ``plan`` needs ``grid``, ``d_so_m`` and ``cspace_free`` (an ``OfflinePlan``); ``areas`` are dynamic
    areas with ``cells_rc`` int [K, 2] (already buffered), ``n_obstacles`` and ``dense``;
    ``obstacles_xy`` (K, 2) / ``obstacle_radii_m`` (K,) the visible dynamic obstacles x_do. ``speeds``:
    the planner's `StaticSpeeds` of this plan (without, the static parts are computed anew).
    """
    grid = plan.grid
    h, w = grid.shape
    areas = tuple(areas)
    if not areas:
        static = speeds.static() if speeds is not None else static_speed(plan)
        F = np.array(static, dtype=np.float64)  # writable copy
    else:
        n_max = max(int(a.n_obstacles) for a in areas)
        free = speeds.free(n_max) if speeds is not None else _free_speed(plan, n_max)
        F = np.array(free, dtype=np.float64)  # writable copy
        flats, values = [], []
        for a in areas:  # loop over areas (few), cells handled vectorised
            rc = np.asarray(a.cells_rc, dtype=np.intp).reshape(-1, 2)
            ok = (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)
            rc = rc[ok]
            value = 0.0 if bool(a.dense) else float(n_max - int(a.n_obstacles) + 1)
            flats.append(rc[:, 0] * w + rc[:, 1])
            values.append(np.full(rc.shape[0], value))
        flat, val = np.concatenate(flats), np.concatenate(values)
        if flat.size:
            order = np.lexsort((val, flat))  # per cell, the slowest area first
            flat, val = flat[order], val[order]
            first = np.concatenate([[True], flat[1:] != flat[:-1]])
            flat, val = flat[first], val[first]
            keep = np.asarray(plan.cspace_free, dtype=bool).reshape(-1)[flat]
            F.reshape(-1)[flat[keep]] = val[keep]
    centres = np.asarray(obstacles_xy, dtype=np.float64).reshape(-1, 2)
    if centres.shape[0]:
        radii = np.broadcast_to(np.asarray(obstacle_radii_m, dtype=np.float64), (centres.shape[0],))
        inflated = radii + cfg.safety_factor * cfg.robot_radius_m
        rows, cols = _disc_cells(grid, centres, inflated)
        F[rows, cols] = 0.0
    return F
