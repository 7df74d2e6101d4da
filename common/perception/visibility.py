"""What the robot sees now (x_v) and what it has monitored so far.

Paper: Sec. 5.1 ("all the visible positions from x_r are denoted as x_v", visibility
range r_v) and the monitoring metric of Sec. 8.1.4 (ratio of observed to free space).
The visible set is computed from the robot's own LaserScan only (never the simulator):
a cell is in x_v when it is free in the static map, lies within r_v of the laser, within
the scan's field of view, and not beyond the free range of the beams that cover its
bearing -- so walls *and people* occlude what lies behind them.

Per cell of the bounding box of radius r_v around the laser (vectorised):

* bearing and distance from the laser;
* fractional beam index f of the bearing; the free range is the *minimum* of the two
  beams bracketing f (conservative at occluding edges), see ``LaserScan.free_ranges_m``;
* visible  <=>  in FOV  and  d <= min(free_range + res/2, r_v)  and  M(x) = 1.
  The half-cell slack lets the free cell right in front of a wall be seen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from common import state_codec as sc
from common.cells import nonzero_rc
from common.errors import ConfigError
from common.geometry import Pose2D
from common.grid import GridMap
from common.scan import LaserScan

__all__ = ["CastRegion", "ObservedMap", "VisibleRegion", "cast_region", "visible_region"]

_TWO_PI = 2.0 * math.pi


class _RegionQueries:
    """What the perception asks of x_v, in terms of `visible_at` of the subclass (a region with a
    stored mask, `VisibleRegion`, or one evaluated on demand, `CastRegion`)."""

    rows: slice
    cols: slice
    grid: GridMap | None

    def visible_at(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Bool [N]: visibility of the bbox cells (r, c) (bbox-relative, in range)."""
        raise NotImplementedError

    def contains_cells(self, cells_rc: np.ndarray) -> np.ndarray:
        """Bool [N]: is each (row, col) cell visible."""
        r, c, inside = _in_box(self, cells_rc)
        out = np.zeros(r.shape[0], dtype=bool)
        out[inside] = self.visible_at(r[inside], c[inside])
        return out

    def contains_xy(self, points_xy: np.ndarray) -> np.ndarray:
        """Bool [N]: does each world point fall in a visible cell."""
        if self.grid is None:
            raise ValueError("contains_xy() needs the region's grid")
        return self.contains_cells(self.grid.cells_from_points(points_xy))

    def count_cells_in(self, groups: Sequence[np.ndarray]) -> np.ndarray:
        """int64 [G]: how many (row, col) cells (absolute) of each group are visible; one gather for
        all groups (e.g. the cells of each dynamic area, at one call's overhead)."""
        if not groups:
            return np.zeros(0, dtype=np.int64)
        sizes = [g.shape[0] for g in groups]
        vis = self.contains_cells(np.concatenate(groups))
        owner = np.repeat(np.arange(len(groups)), sizes)
        return np.bincount(owner[vis], minlength=len(groups)).astype(np.int64)


@dataclass(frozen=True, eq=False)
class VisibleRegion(_RegionQueries):
    """The visible free cells x_v, stored as a bounding box of the grid and a mask in it.

    ``rows``/``cols`` are absolute slices (step 1) into the grid; ``mask`` has shape
    ``(rows.stop - rows.start, cols.stop - cols.start)``. ``grid`` (optional) is needed by
    ``contains_xy`` for the world -> cell transform.
    """

    rows: slice
    cols: slice
    mask: np.ndarray  # bool [h, w] over the bbox
    grid: GridMap | None = None  # the map the region lives in (for contains_xy)

    def __post_init__(self) -> None:
        rows = slice(int(self.rows.start or 0), int(self.rows.stop or 0))
        cols = slice(int(self.cols.start or 0), int(self.cols.stop or 0))
        mask = np.asarray(self.mask, dtype=bool)
        if mask.shape != (max(rows.stop - rows.start, 0), max(cols.stop - cols.start, 0)):
            raise ValueError(f"mask shape {mask.shape} does not match the bbox {rows}, {cols}")
        mask.setflags(write=False)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "cols", cols)
        object.__setattr__(self, "mask", mask)

    @classmethod
    def empty(cls, grid: GridMap | None = None) -> VisibleRegion:
        """A region that sees nothing."""
        return cls(slice(0, 0), slice(0, 0), np.zeros((0, 0), dtype=bool), grid)

    @property
    def count(self) -> int:
        """Number of visible cells."""
        return int(np.count_nonzero(self.mask))

    def full(self, shape: tuple[int, int] | None = None) -> np.ndarray:
        """The region as a bool [H, W] mask of the whole grid."""
        if shape is None:
            if self.grid is None:
                raise ValueError("full() needs a shape when the region has no grid")
            shape = self.grid.shape
        out = np.zeros(shape, dtype=bool)
        out[self.rows, self.cols] = self.mask
        return out

    @property
    def is_empty(self) -> bool:
        """Whether the bounding box holds no cell."""
        return self.mask.size == 0

    def visible_at(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        return self.mask[r, c]


def _normalised_beams(scan: LaserScan, cap_m: float) -> tuple[float, float, np.ndarray]:
    """(angle_min, increment > 0, free ranges) with the beams in increasing angle order."""
    free = scan.free_ranges_m(cap_m)
    a0 = float(scan.angle_min_rad)
    inc = float(scan.angle_increment_rad)
    if inc < 0:
        a0 = a0 + inc * (scan.beam_count - 1)
        inc = -inc
        free = free[::-1]
    return a0, inc, free


def visible_region(scan: LaserScan, pose: Pose2D, *, grid: GridMap, range_m: float) -> VisibleRegion:
    """The free cells in line of sight of the laser within ``range_m`` (x_v of Sec. 5.1).

    ``pose`` is the robot pose in the map frame; the laser pose is ``scan.laser_pose(pose)``.
    The whole bounding box is evaluated; `cast_region` evaluates only the cells asked for.
    """
    return cast_region(scan, pose, grid=grid, range_m=range_m).materialise()


def cast_region(
    scan: LaserScan, pose: Pose2D, *, grid: GridMap, range_m: float
) -> CastRegion | VisibleRegion:
    """`visible_region`, evaluated only at the cells its users ask about (`CastRegion`).

    The perception asks about the target cells not yet observed, a few track positions and the
    dynamic areas' cells: late in a mission a small part of the bounding box, which costs the
    whole-box evaluation most of a millisecond a step on `small`. Each cell gets exactly the value
    `visible_region` gives it (the same float32 operations, element by element).
    """
    if not (math.isfinite(range_m) and range_m > 0):
        raise ConfigError(f"visibility range must be a positive number of metres, got {range_m!r}")
    n = scan.beam_count
    if n == 0 or scan.angle_increment_rad == 0:
        return VisibleRegion.empty(grid)
    lp = scan.laser_pose(pose)
    res = grid.resolution_m
    g = grid.grid_from_world(np.array([[lp.x_m, lp.y_m]]))[0]  # (col, row) continuous
    h, w = grid.shape
    a0, inc, free = _normalised_beams(scan, range_m)
    # The visible region is the star polygon of the beam end points around the laser: its bbox is
    # the bbox of those points (much smaller than the range disc inside rooms).
    bearing = lp.yaw_rad - grid.origin_yaw_rad + a0 + inc * np.arange(n)
    reach = (free + res) / res
    ex_g = np.concatenate([[g[0]], g[0] + reach * np.cos(bearing)])
    ey_g = np.concatenate([[g[1]], g[1] + reach * np.sin(bearing)])
    c0 = max(math.floor(ex_g.min()) - 1, 0)
    c1 = min(math.ceil(ex_g.max()) + 2, w)
    r0 = max(math.floor(ey_g.min()) - 1, 0)
    r1 = min(math.ceil(ey_g.max()) + 2, h)
    if c1 <= c0 or r1 <= r0:
        return VisibleRegion.empty(grid)

    # Offsets of the bbox cell centres from the laser, metres along the grid axes.
    ex = ((np.arange(c0, c1, dtype=np.float32) + np.float32(0.5)) - np.float32(g[0])) * np.float32(res)
    ey = ((np.arange(r0, r1, dtype=np.float32) + np.float32(0.5)) - np.float32(g[1])) * np.float32(res)

    full_circle = inc * n >= _TWO_PI - 1e-9
    # Bearings are measured from the centre of the sweep so that atan2's branch cut lies
    # behind the laser (no float modulo needed): k = fractional beam index + 0.5, and the
    # field of view is 0 <= k < n.
    span = inc * n
    centre_grid = lp.yaw_rad + a0 - 0.5 * inc + 0.5 * span - grid.origin_yaw_rad
    # Between two beams the free range is interpolated when the two returns are close (a wall
    # seen at a grazing angle), and is the nearer one at an occluding edge (a person in front of
    # a far wall): |a - b| <= 0.1 max(a, b) + 0.1 m counts as close.
    idx = np.arange(-1, n + 1)
    if full_circle:
        t_a, t_b = free[idx % n], free[(idx + 1) % n]
    else:
        t_a, t_b = free[np.clip(idx, 0, n - 1)], free[np.clip(idx + 1, 0, n - 1)]
    t_a, t_b = t_a.astype(np.float32), t_b.astype(np.float32)
    smooth = np.abs(t_a - t_b) <= 0.1 * np.maximum(t_a, t_b) + 0.1
    # per gap between beams: limit = base + slope * frac, i.e. a + (b - a) frac where the two returns
    # are close and min(a, b) + 0 frac (exactly min(a, b)) at an occluding edge
    base = np.where(smooth, t_a, np.minimum(t_a, t_b)).astype(np.float32)
    slope = np.where(smooth, t_b - t_a, np.float32(0.0)).astype(np.float32)
    beams = _Beams(
        n=n, full_circle=bool(full_circle), cs=np.float32(math.cos(centre_grid)),
        sn=np.float32(math.sin(centre_grid)), inv_inc=np.float32(1.0 / inc), half_n=np.float32(0.5 * n),
        base=base, slope=slope, half_res=np.float32(0.5 * res), range_m=np.float32(range_m),
    )
    return CastRegion(slice(r0, r1), slice(c0, c1), ex, ey, grid.free[r0:r1, c0:c1], beams, grid)


@dataclass(frozen=True, eq=False)
class _Beams:
    """What a cell's visibility needs from the scan (see `_visible`)."""

    n: int  # beams
    full_circle: bool
    cs: np.float32  # cos, sin of the sweep's centre bearing (grid frame)
    sn: np.float32
    inv_inc: np.float32  # 1 / beam increment
    half_n: np.float32  # 0.5 n
    base: np.ndarray  # float32 [n + 2]: free range at the gap's lower beam (see `cast_region`)
    slope: np.ndarray  # float32 [n + 2]: its change over the gap
    half_res: np.float32
    range_m: np.float32


def _visible(EX: np.ndarray, EY: np.ndarray, free: np.ndarray, b: _Beams) -> np.ndarray:
    """Bool: visible cells at offsets (EX, EY) from the laser (metres, grid axes; broadcast) that are
    free in the map. Element by element, so a cell gets the same value whatever else is evaluated."""
    dist = np.sqrt(EX * EX + EY * EY)  # float32
    RX = b.cs * EX + b.sn * EY
    RY = b.cs * EY - b.sn * EX
    k = np.arctan2(RY, RX)
    k *= b.inv_inc
    k += b.half_n
    frac = k - np.float32(0.5)
    fl = np.floor(frac)
    lo = fl.astype(np.int32)  # beam at or before the bearing
    frac -= fl
    np.clip(lo, -1, b.n, out=lo)
    lo += 1
    limit = np.take(b.slope, lo)
    limit *= frac
    limit += np.take(b.base, lo)
    limit += b.half_res
    np.minimum(limit, b.range_m, out=limit)
    mask = (dist <= limit) & free
    if not b.full_circle:
        mask &= (k >= 0) & (k < np.float32(b.n))
    return mask


_GATHER_SHARE = 0.5  # cells gathered one by one cost ~2x a cell of the whole box (numpy, float32)


class CastRegion(_RegionQueries):
    """x_v of one scan, evaluated cell by cell on demand: the interface of `VisibleRegion` that the
    perception uses (``rows``, ``cols``, `visible_at`, `count_cells_in`, `contains_cells`, `contains_xy`),
    and ``mask`` (the whole bounding box, computed once when first asked for)."""

    def __init__(self, rows: slice, cols: slice, ex: np.ndarray, ey: np.ndarray, free: np.ndarray,
                 beams: _Beams, grid: GridMap) -> None:
        self.rows, self.cols, self.grid = rows, cols, grid
        self._ex, self._ey, self._free, self._beams = ex, ey, free, beams
        self._mask: np.ndarray | None = None

    is_empty = False  # a cast region has a non-empty bounding box

    @property
    def mask(self) -> np.ndarray:
        if self._mask is None:
            m = _visible(self._ex[None, :], self._ey[:, None], self._free, self._beams)
            m.setflags(write=False)
            self._mask = m
        return self._mask

    def materialise(self) -> VisibleRegion:
        return VisibleRegion(self.rows, self.cols, self.mask, self.grid)

    @property
    def count(self) -> int:
        return int(np.count_nonzero(self.mask))

    def visible_at(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Bool [N]: visibility of the bbox cells (r, c) (bbox-relative, in range). Many cells at once
        evaluate the whole box instead (cheaper per cell than gathering them), kept for later asks."""
        if self._mask is None and r.size <= _GATHER_SHARE * self._free.size:
            return _visible(self._ex[c], self._ey[r], self._free[r, c], self._beams)
        return self.mask[r, c]


def _in_box(region, cells_rc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bbox-relative (row, col) of absolute cells and whether each lies in the region's bbox."""
    rc = np.asarray(cells_rc, dtype=np.int64).reshape(-1, 2)
    r = rc[:, 0] - region.rows.start
    c = rc[:, 1] - region.cols.start
    h, w = region.rows.stop - region.rows.start, region.cols.stop - region.cols.start
    return r, c, (r >= 0) & (r < h) & (c >= 0) & (c < w)


class ObservedMap:
    """Cells monitored so far: the running union of x_v over the mission (Sec. 8.1.4).

    ``target`` is the set of cells to monitor (e.g. ``monitor_target``: the free cells
    reachable from the start). Cells the high-level planner gives up on (eq. (5) wait
    expired) are ``discard``-ed; ``remaining`` = target & ~observed & ~discarded.
    """

    def __init__(self, grid: GridMap, target: np.ndarray) -> None:
        target = np.asarray(target, dtype=bool)
        if target.shape != grid.shape:
            raise ValueError(f"target shape {target.shape} differs from the grid {grid.shape}")
        self.grid = grid
        self._target = target.copy()
        self._target.setflags(write=False)
        self._observed = np.zeros(grid.shape, dtype=bool)
        self._discarded = np.zeros(grid.shape, dtype=bool)
        self._remaining = target.copy()  # target & ~observed & ~discarded, kept up to date
        self._n_target = int(np.count_nonzero(target))
        self._n_observed_target = 0

    def state(self) -> dict:
        """The observed and discarded cells (the target comes from the set-up; the rest follows)."""
        return {"observed": self._observed.copy(), "discarded": self._discarded.copy()}

    def restore(self, state: dict, where: str = "observed") -> None:
        """Back to a `state` of a map of the same grid and target."""
        shape = self._target.shape
        obs = sc.array(state, "observed", where, np.bool_, shape)
        disc = sc.array(state, "discarded", where, np.bool_, shape)
        if np.any(obs & ~self._target) or np.any(disc & ~self._target):
            raise sc.StateError(f"{where}: observed or discarded cells outside the target")
        self._observed, self._discarded = obs.copy(), disc.copy()
        self._remaining = self._target & ~obs & ~disc
        self._n_observed_target = int(np.count_nonzero(obs))

    @property
    def target(self) -> np.ndarray:
        return self._target

    @property
    def observed(self) -> np.ndarray:
        """Bool [H, W] read-only view: cells of the target seen at least once."""
        v = self._observed.view()
        v.setflags(write=False)
        return v

    @property
    def discarded(self) -> np.ndarray:
        """Bool [H, W] read-only view: target cells given up (never observed at discard time)."""
        v = self._discarded.view()
        v.setflags(write=False)
        return v

    @property
    def remaining(self) -> np.ndarray:
        """Bool [H, W]: target cells still to monitor (a fresh copy, maintained incrementally)."""
        return self._remaining.copy()

    @property
    def remaining_view(self) -> np.ndarray:
        """Bool [H, W] read-only view of `remaining` (no copy: valid until the next update)."""
        v = self._remaining.view()
        v.setflags(write=False)
        return v

    @property
    def target_count(self) -> int:
        return self._n_target

    @property
    def observed_count(self) -> int:
        return self._n_observed_target

    @property
    def monitored_ratio(self) -> float:
        """Observed target cells / target cells (1.0 for an empty target)."""
        return self._n_observed_target / self._n_target if self._n_target else 1.0

    def update(self, region: VisibleRegion | CastRegion) -> int:
        """Mark the region's cells observed; return the number of newly observed target cells."""
        return int(self._observe(region)[0].size)

    def update_cells(self, region: VisibleRegion | CastRegion) -> np.ndarray:
        """Like `update`, but return the newly observed target cells as flat indices (int64)."""
        r, c = self._observe(region)
        if r.size == 0:
            return np.zeros(0, dtype=np.int64)
        flat = np.ravel_multi_index((r + region.rows.start, c + region.cols.start), self.grid.shape)
        return flat.astype(np.int64)

    def _observe(self, region: VisibleRegion | CastRegion) -> tuple[np.ndarray, np.ndarray]:
        """Mark the newly observed target cells; their bbox-relative (rows, cols), row-major. Only
        the target cells not yet observed are asked about (a `CastRegion` evaluates just those)."""
        if region.is_empty:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        obs = self._observed[region.rows, region.cols]
        r, c = nonzero_rc(self._target[region.rows, region.cols] & ~obs)
        if r.size:
            seen = region.visible_at(r, c)
            r, c = r[seen], c[seen]
        if r.size:
            obs[r, c] = True
            self._remaining[region.rows, region.cols][r, c] = False
            self._n_observed_target += int(r.size)
        return r, c

    def mark_observed(self, cells_flat: np.ndarray) -> int:
        """Mark cells (flat indices) observed, e.g. from another process's delta; return the new count."""
        idx = np.asarray(cells_flat, dtype=np.int64).ravel()
        if idx.size == 0:
            return 0
        if idx.min() < 0 or idx.max() >= self._observed.size:
            raise ValueError("observed cell index outside the grid")
        flat_obs, flat_target = self._observed.reshape(-1), self._target.reshape(-1)
        new = idx[flat_target[idx] & ~flat_obs[idx]]
        new = np.unique(new)
        flat_obs[new] = True
        self._remaining.reshape(-1)[new] = False
        self._n_observed_target += int(new.size)
        return int(new.size)

    def discard(self, mask: np.ndarray) -> int:
        """Give up the remaining target cells of ``mask`` (bool [H, W]); return how many."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self._target.shape:
            raise ValueError(f"discard mask shape {mask.shape} differs from the grid {self._target.shape}")
        new = mask & self._remaining
        self._discarded |= new
        self._remaining &= ~new
        return int(np.count_nonzero(new))
