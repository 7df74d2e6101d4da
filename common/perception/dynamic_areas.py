"""Dynamic areas A_d^obs from the obstacle trajectories: Alg. 3 lines 4-7, Fig. 13,
eq. (6) density, Sec. 8.2.4 memory modes and Sec. 8.3.1 projection.

Construction (every control period):

1. Per track i, the points chi_do_i (minus the points forgotten by memory mode (iii))
   plus, when ``projection_s`` > 0 and the track is visible and moving, its predicted
   positions p + v t for t in (0, projection_s] (Sec. 8.3.1; cut at the first
   prediction on a non-free cell).
2. A_d_i = convex_hull(points_i) buffered by the track's radius (Alg. 3 line 6; the
   buffer gives a standing person an area, its footprint).
3. Merge (Fig. 13c): areas whose polygons intersect (touching counts) are replaced by
   the convex hull of all their members; repeated until no two areas intersect.
4. |A| = free cells whose centre lies in the (unbuffered) polygon (>= 1); n_do = cells
   of |A| covered by the footprint discs of the alive tracks whose position is inside
   the area (and of their predicted positions); density = n_do / |A|; dense when
   density > O_th (eq. (6)). ``n_obstacles`` = number of those tracks (used by eq. (6)
   as n_do_i for the speed of non-dense areas). ``cells_rc`` are the free cells of the
   polygon buffered by ``margin_m`` (Sec. 8.2.3 safety distance): what the planner
   blocks or slows.
5. Memory (Sec. 8.2.4). An area is *in sight* when more than ``in_sight_fraction`` of
   its |A| cells are in the current visible region; it is *seen empty* when in sight
   and no visible track lies inside it.
   (i)   ``keep_all``: every area is returned.
   (ii)  ``forget_empty_areas``: a seen-empty area is hidden (its points are kept); it
         stays hidden, also when out of sight, until a visible obstacle is inside it
         again or a member track adds new points (then it is restored).
   (iii) ``forget_all``: the points of a seen-empty area's members are dropped for
         good and the area disappears.
   (iv)  ``forget_in_sight``: areas in sight are not returned; the others are.

Rasterisation (``rasterize_polygon``) tests the cell centres of the polygon's bbox with
``shapely.contains_xy``; results are cached by polygon, so an area whose hull did not
change (the common case: people moving inside their area) is not rasterised again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from common.cells import nonzero_rc
from common.defaults import MEMORY_MODE, MEMORY_MODES, O_TH
from common.errors import ConfigError
from common.grid import GridMap
from common.perception.tracking import Track
from common.perception.visibility import CastRegion, VisibleRegion

__all__ = [
    "MEMORY_MODES",
    "DynamicArea",
    "DynamicAreaBuilder",
    "DynamicAreaConfig",
    "ObstacleSet",
    "projected_obstacles",
    "rasterize_polygon",
]


@dataclass(frozen=True)
class DynamicAreaConfig:
    o_th: float = O_TH  # occupancy threshold O_th as a fraction in [0, 1]: dense if density > o_th
    memory_mode: str = MEMORY_MODE  # one of MEMORY_MODES (Sec. 8.2.4 (i)-(iv))
    margin_m: float = 0.3  # safety margin added around each area for planning, metres
    projection_s: float = 0.0  # Sec. 8.3.1 prediction horizon, seconds (0 = off)
    projection_step_s: float = 0.25  # time step between predicted positions, seconds
    projection_min_speed_mps: float = 0.05  # tracks slower than this are not projected
    in_sight_fraction: float = 0.5  # an area is in sight when more than this of its cells are visible
    min_area_m2: float = 0.01  # polygons smaller than this are ignored as noise, m^2
    buffer_quad_segs: int = 4  # segments per quarter circle when buffering polygons
    out_of_sight_horizon_s: float = 30.0  # a track unseen this long no longer counts in a density, s

    def __post_init__(self) -> None:
        if self.memory_mode not in MEMORY_MODES:
            raise ConfigError(
                f"dynamic_areas.memory_mode must be one of {MEMORY_MODES}, got {self.memory_mode!r}"
            )
        if not (isinstance(self.o_th, (int, float)) and 0.0 <= self.o_th <= 1.0):
            raise ConfigError(f"dynamic_areas.o_th must be a fraction in [0, 1], got {self.o_th!r}")
        if not (isinstance(self.in_sight_fraction, (int, float)) and 0.0 <= self.in_sight_fraction < 1.0):
            raise ConfigError(
                f"dynamic_areas.in_sight_fraction must be in [0, 1), got {self.in_sight_fraction!r}"
            )
        names = (
            "margin_m", "projection_s", "projection_min_speed_mps", "min_area_m2", "out_of_sight_horizon_s"
        )
        for name in names:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"dynamic_areas.{name} must be a non-negative number, got {v!r}")
        v = self.projection_step_s
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ConfigError(f"dynamic_areas.projection_step_s must be a positive number, got {v!r}")
        if not (isinstance(self.buffer_quad_segs, int) and self.buffer_quad_segs >= 1):
            raise ConfigError(
                f"dynamic_areas.buffer_quad_segs must be an integer >= 1, got {self.buffer_quad_segs!r}"
            )


@dataclass(frozen=True, eq=False)
class DynamicArea:
    """One dynamic area A_d_i^obs."""

    area_id: int  # smallest member track id (stable while that track is a member)
    polygon: BaseGeometry  # shapely polygon in world metres, without the safety margin
    cells_rc: np.ndarray  # int32 [K, 2] free cells inside polygon.buffer(margin_m)
    area_cells: int  # |A|: free cells inside the unbuffered polygon (>= 1)
    n_do_cells: int  # cells of |A| covered by the footprints of the obstacles inside
    n_obstacles: int  # alive tracks whose position is inside the area
    density: float  # n_do_cells / area_cells
    dense: bool  # density > o_th
    track_ids: tuple[int, ...]  # member tracks (whose points built the area), sorted
    in_sight: bool = False  # more than in_sight_fraction of |A| visible now
    obstacle_track_ids: tuple[int, ...] = ()  # the n_obstacles tracks, sorted


@dataclass(frozen=True, eq=False)
class ObstacleSet:
    """Obstacle positions x_do for the planner: alive tracks plus Sec. 8.3.1 predictions."""

    points_xy: np.ndarray  # float [K, 2] world metres
    radii_m: np.ndarray  # float [K]
    track_ids: np.ndarray  # int [K]
    predicted: np.ndarray  # bool [K]: a projected future position, not a current one
    visible: np.ndarray  # bool [K]: the track was detected in the latest scan

    @classmethod
    def empty(cls) -> ObstacleSet:
        none = np.zeros(0, dtype=bool)
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64), none, none.copy())


# --------------------------------------------------------------------------- rasterisation
def _bbox_cells(grid: GridMap, bounds: tuple[float, float, float, float], pad: int = 0):
    """Row / col slices of the grid covering a world bbox (clipped), or None if outside."""
    x0, y0, x1, y1 = bounds
    corners = grid.grid_from_world(np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]]))
    h, w = grid.shape
    c0 = max(math.floor(corners[:, 0].min()) - pad, 0)
    c1 = min(math.floor(corners[:, 0].max()) + 1 + pad, w)
    r0 = max(math.floor(corners[:, 1].min()) - pad, 0)
    r1 = min(math.floor(corners[:, 1].max()) + 1 + pad, h)
    if c1 <= c0 or r1 <= r0:
        return None
    return slice(r0, r1), slice(c0, c1)


def _raster_mask(grid: GridMap, polygon: BaseGeometry, free_only: bool = True):
    """(rows, cols, mask) of the cells whose centre is inside the polygon, or None."""
    if polygon.is_empty:
        return None
    box = _bbox_cells(grid, polygon.bounds)
    if box is None:
        return None
    rows, cols = box
    cc, rr = np.meshgrid(np.arange(cols.start, cols.stop) + 0.5, np.arange(rows.start, rows.stop) + 0.5)
    xy = grid.world_from_grid(np.stack([cc.ravel(), rr.ravel()], axis=1))
    inside = shapely.contains_xy(polygon, xy[:, 0], xy[:, 1]).reshape(cc.shape)
    if free_only:
        inside &= grid.free[rows, cols]
    return rows, cols, inside


def _raster_convex(grid: GridMap, polygon: BaseGeometry, free_only: bool = True):
    """Scan-line version of ``_raster_mask`` for a convex polygon (every area here is convex).

    Per cell row, the row centre line crosses the polygon in one interval [x_lo, x_hi] of
    grid columns; a cell is inside when its centre is strictly inside the interval.
    """
    if polygon.geom_type != "Polygon" or polygon.is_empty:
        return _raster_mask(grid, polygon, free_only)
    ring = grid.grid_from_world(shapely.get_coordinates(polygon.exterior))  # (col, row), closed
    h, w = grid.shape
    r0 = max(math.floor(ring[:, 1].min()), 0)
    r1 = min(math.floor(ring[:, 1].max()) + 1, h)
    c0 = max(math.floor(ring[:, 0].min()), 0)
    c1 = min(math.floor(ring[:, 0].max()) + 1, w)
    if r1 <= r0 or c1 <= c0:
        return None
    x0, y0 = ring[:-1, 0], ring[:-1, 1]
    x1, y1 = ring[1:, 0], ring[1:, 1]
    yc = np.arange(r0, r1) + 0.5
    lo_y, hi_y = np.minimum(y0, y1), np.maximum(y0, y1)
    cross = (lo_y[None, :] <= yc[:, None]) & (yc[:, None] < hi_y[None, :])  # [R, E]
    dy = np.where(y1 != y0, y1 - y0, 1.0)
    xs = x0[None, :] + (yc[:, None] - y0[None, :]) * ((x1 - x0) / dy)[None, :]
    x_lo = np.where(cross, xs, np.inf).min(axis=1)
    x_hi = np.where(cross, xs, -np.inf).max(axis=1)
    xc = np.arange(c0, c1) + 0.5
    mask = (xc[None, :] > x_lo[:, None]) & (xc[None, :] < x_hi[:, None])
    rows, cols = slice(r0, r1), slice(c0, c1)
    if free_only:
        mask &= grid.free[rows, cols]
    return rows, cols, mask


def _cells_of(rows: slice, cols: slice, mask: np.ndarray) -> np.ndarray:
    r, c = nonzero_rc(mask)
    return np.stack([r + rows.start, c + cols.start], axis=1).astype(np.int32)


def rasterize_polygon(grid: GridMap, polygon: BaseGeometry, *, free_only: bool = True) -> np.ndarray:
    """Cells (int32 [K, 2] as (row, col)) whose centre lies inside ``polygon`` (free ones only by default)."""
    out = _raster_mask(grid, polygon, free_only)
    if out is None:
        return np.zeros((0, 2), dtype=np.int32)
    return _cells_of(*out)


def _disc_count(grid: GridMap, rows: slice, cols: slice, mask: np.ndarray, centres_xy, radii_m) -> int:
    """Cells of ``mask`` (a bbox mask) covered by the union of the discs (all discs at once)."""
    radii = np.asarray(radii_m, dtype=np.float64).reshape(-1)
    if radii.shape[0] == 0 or mask.size == 0:
        return 0
    g = grid.grid_from_world(np.asarray(centres_xy, dtype=np.float64).reshape(-1, 2))  # (col, row)
    rc = radii / grid.resolution_m
    half = math.ceil(float(rc.max())) + 1
    off = np.arange(-half, half + 1)
    base_c = np.floor(g[:, 0]).astype(np.int64)
    base_r = np.floor(g[:, 1]).astype(np.int64)
    cc = base_c[:, None, None] + off[None, None, :]  # [K, 1, S]
    rr = base_r[:, None, None] + off[None, :, None]  # [K, S, 1]
    dx = cc + 0.5 - g[:, 0, None, None]
    dy = rr + 0.5 - g[:, 1, None, None]
    h, w = mask.shape
    lr = rr - rows.start
    lc = cc - cols.start
    keep = ((dx * dx + dy * dy) <= (rc * rc)[:, None, None]) & (lr >= 0) & (lr < h) & (lc >= 0) & (lc < w)
    cover = np.zeros(h * w, dtype=bool)
    cover[(lr * w + lc)[keep]] = True
    return int(np.count_nonzero(cover & mask.ravel()))


# --------------------------------------------------------------------------- projection
def _predictions(track: Track, cfg: DynamicAreaConfig, grid: GridMap) -> np.ndarray:
    """Sec. 8.3.1: p + v t for t in (0, projection_s], cut at the first non-free cell."""
    if cfg.projection_s <= 0 or not (track.alive and track.visible):
        return np.zeros((0, 2))
    if track.speed_mps < cfg.projection_min_speed_mps:
        return np.zeros((0, 2))
    n = max(1, math.ceil(cfg.projection_s / cfg.projection_step_s - 1e-9))
    t = np.linspace(cfg.projection_s / n, cfg.projection_s, n)
    pts = np.asarray(track.position_xy)[None, :] + t[:, None] * np.asarray(track.velocity_xy)[None, :]
    rc = grid.cells_from_points(pts)
    ok = grid.contains_cells(rc)
    ok[ok] = grid.free[rc[ok, 0], rc[ok, 1]]
    n_ok = int(np.argmin(ok)) if not ok.all() else n
    return pts[:n_ok]


def projected_obstacles(
    tracks, *, grid: GridMap, cfg: DynamicAreaConfig | None = None, _preds: dict | None = None
) -> ObstacleSet:
    """x_do for eq. (6): the alive tracks' positions, plus predictions when projection_s > 0."""
    cfg = cfg or DynamicAreaConfig()
    if cfg.projection_s <= 0:  # no predictions (the default): one row per alive track, as below
        alive = [t for t in tracks if t.alive]
        if not alive:
            return ObstacleSet.empty()
        k = len(alive)
        return ObstacleSet(
            np.array([t.position_xy for t in alive], dtype=np.float64).reshape(k, 2),
            np.array([t.radius_m for t in alive], dtype=np.float64),
            np.array([t.track_id for t in alive], dtype=np.int64),
            np.zeros(k, dtype=bool),
            np.array([bool(t.visible) for t in alive], dtype=bool),
        )
    pts, rad, ids, pred, vis = [], [], [], [], []
    for t in tracks:
        if not t.alive:
            continue
        p = _preds[t.track_id] if _preds is not None else _predictions(t, cfg, grid)
        k = 1 + p.shape[0]
        pts.append(np.vstack([np.asarray(t.position_xy).reshape(1, 2), p]))
        rad.append(np.full(k, t.radius_m))
        ids.append(np.full(k, t.track_id, dtype=np.int64))
        pred.append(np.arange(k) > 0)
        vis.append(np.full(k, bool(t.visible)))
    if not pts:
        return ObstacleSet.empty()
    return ObstacleSet(np.vstack(pts), np.concatenate(rad), np.concatenate(ids), np.concatenate(pred),
                       np.concatenate(vis))


# --------------------------------------------------------------------------- builder
@dataclass
class _TrackGeom:
    first_stamp: float
    cut_stamp: float
    n: int  # trajectory points consumed
    hull_xy: np.ndarray  # vertices of the hull of the kept points
    poly: BaseGeometry | None = None  # hull buffered by poly_rad (no predictions)
    poly_rad: float = -1.0


@dataclass
class _Raster:
    rows: slice
    cols: slice
    mask: np.ndarray  # |A| cells in the bbox
    area_cells: int
    cells_rc: np.ndarray  # buffered by the margin
    mask_rc: np.ndarray  # int64 [area_cells, 2]: the (row, col) map cells of the mask, read-only
    used: int = field(default=0)
    disc_memo: tuple | None = None  # (disc centres and radii as bytes, their n_do on this raster)


def _intersecting_pairs(polys: list[BaseGeometry]) -> np.ndarray:
    """int [2, M]: the pairs i < j of polygons that intersect (touching counts), in no set order.

    Bounding boxes first (boxes that do not meet hold polygons that do not), then GEOS's exact
    ``intersects`` on the candidate pairs: the pairs an STRtree query with that predicate gives,
    without building a tree every cycle. `_components` does not depend on the pairs' order.
    """
    n = len(polys)
    b = shapely.bounds(polys)
    i, j = np.triu_indices(n, 1)
    near = (b[i, 0] <= b[j, 2]) & (b[j, 0] <= b[i, 2]) & (b[i, 1] <= b[j, 3]) & (b[j, 1] <= b[i, 3])
    i, j = i[near], j[near]
    if i.size:
        geoms = np.empty(n, dtype=object)
        geoms[:] = polys
        hit = shapely.intersects(geoms[i], geoms[j])
        i, j = i[hit], j[hit]
    return np.stack([i, j]).astype(np.int64)


def _components(n: int, pairs: np.ndarray) -> list[list[int]]:
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in pairs.T.tolist():
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


class DynamicAreaBuilder:
    """Builds A_d^obs every control period from the tracker's tracks (see module doc)."""

    def __init__(self, grid: GridMap, cfg: DynamicAreaConfig | None = None) -> None:
        self.grid = grid
        self.cfg = cfg or DynamicAreaConfig()
        self._geom: dict[int, _TrackGeom] = {}
        self._cut: dict[int, float] = {}  # mode (iii): points with stamp <= cut are forgotten
        self._hidden: dict[int, tuple[int, float]] = {}  # mode (ii): track -> (revision, cut) when hidden
        self._raster: dict[bytes, _Raster] = {}
        self._raster_obj: dict[int, list] = {}  # id(polygon) -> [it, its raster, cycle last asked]
        self._cycle = 0
        self.hidden_areas: tuple[DynamicArea, ...] = ()  # built but not returned this cycle
        self.obstacles: ObstacleSet = ObstacleSet.empty()  # x_do of this cycle (with predictions)
        self.forgotten_track_ids: tuple[int, ...] = ()  # dead tracks with no points left (mode (iii))
        # the last merge: (its polygons, their members, the merged polygons, their members)
        self._merge_memo: tuple | None = None

    # -- per-track hulls ----------------------------------------------------------
    def _track_geom(self, t: Track) -> _TrackGeom | None:
        """Hull of the track's kept points, updated incrementally (None if no points are kept)."""
        traj, st = t.trajectory_xy, t.stamps_s
        cut = self._cut.get(t.track_id, -math.inf)
        if traj.shape[0] == 0 or st[-1] <= cut:
            self._geom.pop(t.track_id, None)
            return None
        g = self._geom.get(t.track_id)
        first = float(st[0])
        if g is not None and g.first_stamp == first and g.cut_stamp == cut and g.n <= traj.shape[0]:
            if g.n == traj.shape[0]:
                return g
            pts = np.vstack([g.hull_xy, traj[g.n :]])
        else:
            g = None
            start = int(np.searchsorted(st, cut, side="right")) if cut > -math.inf else 0
            pts = traj[start:]
        hull = shapely.get_coordinates(shapely.MultiPoint(pts).convex_hull)
        if g is not None and np.array_equal(hull, g.hull_xy):
            g.n = int(traj.shape[0])  # new points inside the old hull: same polygon
            return g
        g = _TrackGeom(first, cut, int(traj.shape[0]), hull)
        self._geom[t.track_id] = g
        return g

    def _track_polygon(self, t: Track, pred: np.ndarray) -> BaseGeometry | None:
        cfg = self.cfg
        g = self._track_geom(t)
        rad = round(max(float(t.radius_m), 0.0), 2)
        if g is not None and pred.shape[0] == 0 and g.poly is not None and g.poly_rad == rad:
            return g.poly
        if g is None:
            if pred.shape[0] == 0:
                return None
            hull = np.asarray(t.position_xy, dtype=np.float64).reshape(1, 2)
        else:
            hull = g.hull_xy
        pts = np.vstack([hull, pred]) if pred.shape[0] else hull
        poly = shapely.MultiPoint(pts).convex_hull.buffer(rad, quad_segs=cfg.buffer_quad_segs)
        if g is not None and pred.shape[0] == 0:
            g.poly, g.poly_rad = poly, rad
        return poly

    def _raster_of(self, poly: BaseGeometry) -> _Raster:
        hit = self._raster_obj.get(id(poly))
        if hit is not None and hit[0] is poly:  # the same polygon object as a cycle before
            hit[1].used = hit[2] = self._cycle
            return hit[1]
        key = shapely.to_wkb(poly)
        r = self._raster.get(key)
        if r is None:
            m = _raster_convex(self.grid, poly)
            if m is None:
                rows, cols, mask = slice(0, 0), slice(0, 0), np.zeros((0, 0), dtype=bool)
            else:
                rows, cols, mask = m
            margin = self.cfg.margin_m
            if margin > 0:
                mb = _raster_convex(self.grid, poly.buffer(margin, quad_segs=self.cfg.buffer_quad_segs))
                cells = _cells_of(*mb) if mb is not None else np.zeros((0, 2), dtype=np.int32)
            else:
                cells = _cells_of(rows, cols, mask)
            cells.setflags(write=False)
            mr, mc = nonzero_rc(mask)
            mask_rc = np.stack([mr + rows.start, mc + cols.start], axis=1).astype(np.int64)
            mask_rc.setflags(write=False)
            r = _Raster(rows, cols, mask, mr.size, cells, mask_rc)
            self._raster[key] = r
        r.used = self._cycle
        self._raster_obj[id(poly)] = [poly, r, self._cycle]
        return r

    @staticmethod
    def _merge(polys: list[BaseGeometry], members: list[list[int]]) -> tuple[list, list]:
        """Merge intersecting areas into the hull of their members until none intersect."""
        while len(polys) > 1:
            pairs = _intersecting_pairs(polys)
            if pairs.shape[1] == 0:
                break
            new_polys, new_members = [], []
            for comp in _components(len(polys), pairs):
                if len(comp) == 1:
                    new_polys.append(polys[comp[0]])
                    new_members.append(members[comp[0]])
                else:
                    new_polys.append(shapely.GeometryCollection([polys[i] for i in comp]).convex_hull)
                    new_members.append(sorted(m for i in comp for m in members[i]))
            polys, members = new_polys, new_members
        return polys, members

    # -- main entry -----------------------------------------------------------------
    def update(
        self, tracks, *, region: VisibleRegion | CastRegion, now_s: float | None = None
    ) -> tuple[DynamicArea, ...]:
        """Alg. 3 lines 4-7 plus merging, density and the memory mode; areas sorted by id.

        ``now_s`` (the scan's stamp) ages the tracks out of sight: one not seen for longer than
        ``out_of_sight_horizon_s`` stays alive for the tracker but no longer counts in a density.
        """
        cfg, grid = self.cfg, self.grid
        self._cycle += 1
        tracks = tuple(tracks)
        by_id = {t.track_id: t for t in tracks}
        for tid in [k for k in self._geom if k not in by_id]:
            del self._geom[tid]
        preds = {t.track_id: _predictions(t, cfg, grid) for t in tracks}
        self.obstacles = projected_obstacles(tracks, grid=grid, cfg=cfg, _preds=preds)

        # 1-2: one polygon per track.
        polys: list[BaseGeometry] = []
        members: list[list[int]] = []
        for t in tracks:
            poly = self._track_polygon(t, preds[t.track_id])
            if poly is None or poly.is_empty or poly.area < cfg.min_area_m2:
                continue
            polys.append(poly)
            members.append([t.track_id])

        # 3: merge intersecting areas into the hull of their members until none intersect. Most
        # cycles bring the very same polygons (only moving tracks get new ones): the same result.
        memo = self._merge_memo
        if (memo is not None and len(memo[0]) == len(polys) and memo[1] == members
                and all(a is b for a, b in zip(memo[0], polys, strict=True))):
            polys, members = list(memo[2]), [list(m) for m in memo[3]]
        else:
            merge_in = (polys, [list(m) for m in members])
            polys, members = self._merge(polys, members)
            self._merge_memo = (*merge_in, tuple(polys), tuple(tuple(m) for m in members))

        # 4: rasterise (cached), density, visibility.
        horizon = -math.inf if now_s is None else float(now_s) - cfg.out_of_sight_horizon_s
        alive = [t for t in tracks if t.alive and (t.visible or t.last_seen_s >= horizon)]
        apos = np.array([t.position_xy for t in alive]).reshape(-1, 2)
        avis = np.array([t.visible for t in alive], dtype=bool)
        alive_by_id = {t.track_id: t for t in alive}
        discs: dict[int, tuple[np.ndarray, float]] = {}  # the discs of the tracks inside some area

        def disc(tid: int) -> tuple[np.ndarray, float]:
            d = discs.get(tid)
            if d is None:
                t = alive_by_id[tid]
                centres = np.vstack([np.asarray(t.position_xy).reshape(1, 2), preds[tid]])
                d = discs[tid] = (centres, t.radius_m)
            return d

        shown, hidden = [], []
        forgotten: list[int] = []
        rasters = [self._raster_of(poly) for poly in polys]
        seen = region.count_cells_in([ras.mask_rc for ras in rasters])  # visible cells of each area
        # which alive track is inside which area: one vectorised predicate for all pairs
        if apos.shape[0] and polys:
            geoms = np.array(polys, dtype=object)[:, None]
            inside_all = shapely.contains_xy(geoms, apos[None, :, 0], apos[None, :, 1])
        else:
            inside_all = np.zeros((len(polys), apos.shape[0]), dtype=bool)
        per_area = zip(polys, members, rasters, seen.tolist(), inside_all, strict=True)
        for poly, mem, ras, n_seen, inside in per_area:
            obst_ids = sorted(alive[i].track_id for i in np.flatnonzero(inside))
            if obst_ids:
                ds = [disc(i) for i in obst_ids]
                d_xy = np.vstack([c for c, _ in ds])
                d_r = np.concatenate([np.full(c.shape[0], r) for c, r in ds])
                key = (d_xy.tobytes(), d_r.tobytes())  # the count is a function of the raster and the discs
                if ras.disc_memo is not None and ras.disc_memo[0] == key:
                    n_do = ras.disc_memo[1]
                else:
                    n_do = _disc_count(grid, ras.rows, ras.cols, ras.mask, d_xy, d_r)
                    ras.disc_memo = (key, n_do)
            else:
                n_do = 0
            area_cells = max(ras.area_cells, 1)
            in_sight = ras.area_cells > 0 and n_seen > cfg.in_sight_fraction * ras.area_cells
            has_visible = bool(np.any(inside & avis))
            density = n_do / area_cells
            area = DynamicArea(
                area_id=min(mem), polygon=poly, cells_rc=ras.cells_rc, area_cells=area_cells, n_do_cells=n_do,
                n_obstacles=len(obst_ids), density=density, dense=density > cfg.o_th, track_ids=tuple(mem),
                in_sight=bool(in_sight), obstacle_track_ids=tuple(obst_ids),
            )
            if self._keep(area, mem, by_id, in_sight, has_visible, forgotten):
                shown.append(area)
            else:
                hidden.append(area)

        # drop rasters not used for a few cycles
        if len(self._raster) > 4 * max(len(polys), 8):
            self._raster = {k: v for k, v in self._raster.items() if v.used >= self._cycle - 1}
        if len(self._raster_obj) > 4 * max(len(polys), 8):
            self._raster_obj = {k: v for k, v in self._raster_obj.items() if v[2] >= self._cycle - 1}
        self.forgotten_track_ids = tuple(sorted(forgotten))
        self.hidden_areas = tuple(sorted(hidden, key=lambda a: a.area_id))
        return tuple(sorted(shown, key=lambda a: a.area_id))

    def _keep(self, area, mem, by_id, in_sight: bool, has_visible: bool, forgotten: list[int]) -> bool:
        mode = self.cfg.memory_mode
        if mode == "keep_all":
            return True
        if mode == "forget_in_sight":
            return not in_sight
        seen_empty = in_sight and not has_visible
        if mode == "forget_all":
            if not seen_empty:
                return True
            for tid in mem:
                t = by_id[tid]
                if t.stamps_s.shape[0]:
                    self._cut[tid] = max(self._cut.get(tid, -math.inf), float(t.stamps_s[-1]))
                self._geom.pop(tid, None)
                if not t.alive:
                    forgotten.append(tid)
            return False
        # forget_empty_areas
        keys = {tid: (by_id[tid].revision, self._cut.get(tid, -math.inf)) for tid in mem}
        if has_visible:
            for tid in mem:
                self._hidden.pop(tid, None)
            return True
        if seen_empty:
            self._hidden.update(keys)
            return False
        was_hidden = all(self._hidden.get(tid) == key for tid, key in keys.items())
        return not was_hidden
