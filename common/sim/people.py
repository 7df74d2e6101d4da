"""Moving obstacles (people) of the simulation, paper Sec. 8.1.2.

Each person is a rectangle (length along its heading) that repeatedly draws one of
four manoeuvres with equal probability, with a duration uniform in its range:

- standing still (5-15 s), moving straight (5-20 s), turning left, turning right
  (1-3 s each); turns are arcs at the person's linear speed with yaw rate +-w;
- speeds: slow = (v_r / 3, w_r / 2), fast = (v_r, w_r) of the robot (Sec. 8.1.2).

"The randomly generated maneuver is checked for potential collisions in the
subsequent time step": before every step the next pose of every person is
computed; if the disc around its rectangle (half diagonal + ``person_margin_m``)
would overlap a blocked cell, or the step would leave the person's region (see
below), the manoeuvre is redrawn among the three moving ones (standing still is
always possible, and drawing it here would park people at walls for 5-15 s), up to
``max_redraws`` times, after which the person stands still for this step. A turn
whose arc is refused is made on the spot instead. Checking the disc rather than
the rectangle is what makes that always possible: walking forward only, a
rectangle can wedge itself against a corner where neither a step nor a rotation is
free, and it would then stand there forever. Since the rectangle lies inside the
disc, it never overlaps a static obstacle. People do not avoid each other nor the
robot (the paper: no reciprocal avoidance).

Regions ("many of the obstacles move in almost the same areas ... some manage to
evade the area in which they were initially placed"): people are split evenly
over the regions and start uniformly at random inside their own. A step is
*region-leaving* when the next centre lies outside the region and farther from it
than the current centre (so a person who is outside may always walk back). Such a
step is refused unless its manoeuvre may escape: when a manoeuvre is drawn (at the
end of the previous one) it is allowed to leave with probability
``region_escape_prob``, the paper's "some obstacles manage to evade the area";
redrawn manoeuvres never are, so a person that reached the border turns back.
All updates are vectorised over people.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import IntEnum

import numpy as np
import shapely
from shapely.geometry import Polygon

from common import state_codec as sc
from common.errors import ConfigError, ScenarioError
from common.robot import RobotConfig
from common.sim.collision import BlockedField, discs_hit_blocked
from common.sim.config import SimConfig
from common.sim.kinematics import integrate_arc
from common.world_config import OBSTACLE_SPEEDS

SPEEDS = OBSTACLE_SPEEDS
_PLACE_BATCH = 64  # candidate positions drawn at a time when placing a person
_PLACE_BATCHES = 40  # batches before relaxing "not overlapping other people"


class Manoeuvre(IntEnum):
    STILL = 0
    STRAIGHT = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3


def person_speeds(robot: RobotConfig, speed: str) -> tuple[float, float]:
    """(v_mps, w_rps) of the people: slow (v_r/3, w_r/2) or fast (v_r, w_r), Sec. 8.1.2."""
    if speed == "slow":
        return robot.v_max_mps / 3.0, robot.w_max_rps / 2.0
    if speed == "fast":
        return robot.v_max_mps, robot.w_max_rps
    raise ConfigError(f"people speed must be one of {SPEEDS}, got {speed!r}")


def person_clear_radius_m(cfg: SimConfig) -> float:
    """Radius of the disc a person keeps free of static obstacles: the rectangle's half diagonal
    plus ``person_margin_m``. Any rotation on the spot then stays collision-free."""
    return 0.5 * math.hypot(cfg.person_length_m, cfg.person_width_m) + cfg.person_margin_m


class Crowd:
    """The people: poses, current manoeuvres and their regions, advanced by ``step``."""

    def __init__(
        self,
        field: BlockedField,
        *,
        regions: Sequence[Polygon],
        n_people: int,
        v_mps: float,
        w_rps: float,
        start_xy: np.ndarray,
        cfg: SimConfig,
        rng: np.random.Generator,
    ) -> None:
        if isinstance(n_people, bool) or not isinstance(n_people, (int, np.integer)) or n_people < 0:
            raise ConfigError(f"n_people must be a non-negative integer, got {n_people!r}")
        regions = tuple(regions)
        for i, poly in enumerate(regions):
            if not isinstance(poly, Polygon) or poly.is_empty or not poly.is_valid or poly.area <= 0:
                raise ScenarioError(f"people region {i} must be a valid, non-empty shapely Polygon")
        for poly in regions:
            shapely.prepare(poly)
        self._rect_bounds = _axis_rect_bounds(regions)
        self.field = field
        self.cfg = cfg
        self.regions = regions
        self.v_mps = float(v_mps)
        self.w_rps = float(w_rps)
        n = int(n_people)
        cap = people_capacity(field.grid, regions, cfg)
        if n > cap:
            where = "the people regions" if regions else "the free space"
            raise ScenarioError(f"{n} people do not fit: {where} hold at most {cap} "
                                f"{cfg.person_length_m} x {cfg.person_width_m} m people")
        self.region_of = (np.arange(n) % len(regions)) if regions else np.full(n, -1)
        self.size_m = np.array([cfg.person_length_m, cfg.person_width_m])
        self.clear_radius_m = person_clear_radius_m(cfg)
        self.pose = _place(field, regions, self.region_of, start_xy, cfg, rng)  # [N, 3] x, y, yaw
        self.kind = np.zeros(n, dtype=np.int64)
        self.remaining_s = np.zeros(n)
        self.escape_ok = np.zeros(n, dtype=bool)
        spans = (cfg.still_s, cfg.straight_s, cfg.turn_left_s, cfg.turn_right_s)
        self._dur_lo = np.array([s[0] for s in spans])
        self._dur_hi = np.array([s[1] for s in spans])

    # -- snapshots: what moves (the rest follows from the set-up) ---------------------------------
    _MOVING = (("pose", np.float64, 2), ("kind", np.int64, 1), ("remaining_s", np.float64, 1),
               ("escape_ok", np.bool_, 1))

    def state(self) -> dict:
        return {name: getattr(self, name).copy() for name, _, _ in self._MOVING}

    def restore(self, state: dict) -> None:
        """The moving parts of a `state` of a crowd built alike (same people: shapes are checked)."""
        where = f"simulator.{type(self).__name__}"
        n = self.count
        got = {}
        for name, dtype, ndim in self._MOVING:
            shape = (n, 3) if name == "pose" else (n, 2) if ndim == 2 else (n,)
            got[name] = sc.array(state, name, where, dtype, shape).copy()
        for name, value in got.items():
            setattr(self, name, value)

    @property
    def count(self) -> int:
        return int(self.pose.shape[0])

    def rects(self, pose: np.ndarray | None = None) -> np.ndarray:
        """float [N, 5]: (x, y, yaw, length, width) of every person (or of the given poses)."""
        p = self.pose if pose is None else pose
        return np.concatenate([p, np.broadcast_to(self.size_m, (p.shape[0], 2))], axis=1)

    def _draw(self, idx: np.ndarray, rng: np.random.Generator, *, redraw: bool = False) -> None:
        """New manoeuvres for ``idx``: any of the four when the last one ended, a moving one when
        the last was refused. Only the former may leave the region (with ``region_escape_prob``)."""
        kind = rng.integers(1 if redraw else 0, 4, size=idx.size)
        lo, hi = self._dur_lo[kind], self._dur_hi[kind]
        self.kind[idx] = kind
        self.remaining_s[idx] = lo + (hi - lo) * rng.random(idx.size)
        if redraw or not self.regions:
            self.escape_ok[idx] = False
        else:
            self.escape_ok[idx] = rng.random(idx.size) < self.cfg.region_escape_prob

    def _next_pose(self, idx: np.ndarray, *, in_place: bool = False) -> np.ndarray:
        kind = self.kind[idx]
        v = np.where((kind == Manoeuvre.STILL) | in_place, 0.0, self.v_mps)
        turns = [kind == Manoeuvre.TURN_LEFT, kind == Manoeuvre.TURN_RIGHT]
        w = np.select(turns, [self.w_rps, -self.w_rps], 0.0)
        p = self.pose[idx]
        x, y, yaw = integrate_arc(p[:, 0], p[:, 1], p[:, 2], v, w, self.cfg.dt_s)
        return np.stack([x, y, yaw], axis=1)

    def _acceptable_next(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Next poses of ``idx`` and which are acceptable: free of static obstacles (a moving step is
        checked with the disc around the rectangle, ``clear_radius_m``) and not region-leaving. A
        turn whose arc is refused is made on the spot, which is always acceptable (same disc)."""
        cand = self._next_pose(idx)
        kind = self.kind[idx]
        ok = (kind == Manoeuvre.STILL) | ~discs_hit_blocked(self.field, cand[:, :2], self.clear_radius_m)
        if self.regions:
            ok &= ~self._region_leaving(idx, cand)
        turning = np.flatnonzero(~ok & (kind >= Manoeuvre.TURN_LEFT))
        if turning.size:
            cand[turning] = self._next_pose(idx[turning], in_place=True)
            ok[turning] = True
        return cand, ok

    def _region_leaving(self, idx: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        """bool [len(idx)]: the step to ``nxt`` leaves (or moves away from) the person's region and
        its manoeuvre may not escape."""
        out = np.zeros(idx.size, dtype=bool)
        reg = self.region_of[idx]
        bounds = self._rect_bounds
        if bounds is not None:  # every region is an axis-aligned rectangle: one vectorised test
            b = bounds[reg]
            x, y = nxt[:, 0], nxt[:, 1]
            inside = (b[:, 0] < x) & (x < b[:, 2]) & (b[:, 1] < y) & (y < b[:, 3])
            leaving = ~inside & ~self.escape_ok[idx]
            if not leaving.any():
                return out
        for r, poly in enumerate(self.regions):
            if bounds is not None:
                sel = np.flatnonzero(leaving & (reg == r))
            else:
                sel = np.flatnonzero((reg == r) & ~self.escape_ok[idx])
                if sel.size == 0:
                    continue
                sel = sel[~shapely.contains_xy(poly, nxt[sel, 0], nxt[sel, 1])]
            if sel.size == 0:
                continue
            now = self.pose[idx[sel]]
            d_next = shapely.distance(poly, shapely.points(nxt[sel, 0], nxt[sel, 1]))
            d_now = shapely.distance(poly, shapely.points(now[:, 0], now[:, 1]))
            out[sel] = d_next > d_now + 1e-9
        return out

    def step(self, rng: np.random.Generator, *, robot_xy: np.ndarray | None = None) -> None:
        """Advance every person by one ``cfg.dt_s`` (they ignore the robot: ``robot_xy`` is unused)."""
        n = self.count
        if n == 0:
            return
        cfg = self.cfg
        expired = np.flatnonzero(self.remaining_s <= 1e-9)
        if expired.size:
            self._draw(expired, rng)
        nxt = self.pose.copy()
        pending = np.arange(n)
        for attempt in range(cfg.max_redraws + 1):
            cand, ok = self._acceptable_next(pending)
            nxt[pending[ok]] = cand[ok]
            pending = pending[~ok]
            if pending.size == 0:
                break
            if attempt < cfg.max_redraws:
                self._draw(pending, rng, redraw=True)
        if pending.size:  # no acceptable manoeuvre: stand still now, draw again next step
            self.kind[pending] = Manoeuvre.STILL
            self.remaining_s[pending] = 0.0
        self.pose = nxt
        self.remaining_s = np.maximum(self.remaining_s - cfg.dt_s, 0.0)

    def inside_regions(self) -> np.ndarray:
        """bool [N]: the person's centre lies in its region (True when there are no regions)."""
        out = np.ones(self.count, dtype=bool)
        for r, poly in enumerate(self.regions):
            sel = np.flatnonzero(self.region_of == r)
            out[sel] = shapely.contains_xy(poly, self.pose[sel, 0], self.pose[sel, 1])
        return out


def _axis_rect_bounds(regions: Sequence[Polygon]) -> np.ndarray | None:
    """float [R, 4] (x_min, y_min, x_max, y_max) when every region is an axis-aligned rectangle, else None.

    For such a region, a point is in its interior (``shapely.contains_xy``: the boundary is outside)
    exactly when x_min < x < x_max and y_min < y < y_max: GEOS's orientation tests are exact, and
    with axis-parallel edges they reduce to these comparisons of the coordinates.
    """
    if not regions:
        return None
    out = []
    for poly in regions:
        if len(poly.interiors) or not poly.is_valid:
            return None
        ring = np.asarray(poly.exterior.coords, dtype=np.float64)[:-1]
        x0, y0 = ring.min(axis=0)
        x1, y1 = ring.max(axis=0)
        corner_x = (ring[:, 0] == x0) | (ring[:, 0] == x1)
        corner_y = (ring[:, 1] == y0) | (ring[:, 1] == y1)
        if ring.shape[0] != 4 or not (corner_x.all() and corner_y.all()) or not (x0 < x1 and y0 < y1):
            return None
        if len({(float(x), float(y)) for x, y in ring}) != 4:  # the four corners (valid: in ring order)
            return None
        out.append((x0, y0, x1, y1))
    return np.array(out, dtype=np.float64)


def people_capacity(grid, regions: Sequence[Polygon], cfg: SimConfig) -> int:
    """How many people the map holds: its free area (or that of the smallest people region, times
    the number of regions, since people are split evenly over them) over one person's rectangle."""
    person_m2 = cfg.person_length_m * cfg.person_width_m
    cell_m2 = grid.resolution_m**2
    if not regions:
        return int(np.count_nonzero(grid.free) * cell_m2 / person_m2)
    smallest = min(int(_candidate_cells_of(grid, poly).shape[0]) for poly in regions)
    return int(smallest * cell_m2 / person_m2) * len(regions)


def check_people_fit(scenario, n_people: int, cfg: SimConfig | None = None) -> None:
    """Raise ``ScenarioError`` when ``n_people`` cannot stand on the scenario's free space (issue 18:
    --obstacles 100000 hung in the placement)."""
    cfg = cfg if cfg is not None else SimConfig()
    cap = people_capacity(scenario.grid, tuple(scenario.people_regions), cfg)
    if n_people > cap:
        where = "its people regions" if scenario.people_regions else "its free space"
        raise ScenarioError(f"{n_people} people do not fit on {scenario.name!r}: {where} hold at most {cap} "
                            f"{cfg.person_length_m} x {cfg.person_width_m} m people")


class _Placed:
    """The people placed so far, sorted by a grid cell of side ``cell_m``: "is any placed person
    closer than ``cell_m`` to these candidates" looks only at the 3 x 3 cells around each one, with
    the same differences and ``hypot`` as the whole-crowd comparison, so the same answer, in time
    independent of the crowd's size."""

    _OFF = 2**30

    def __init__(self, cell_m: float) -> None:
        self.cell_m = float(cell_m)
        self.keys = np.zeros(0, np.int64)
        self.xy = np.zeros((0, 2))

    def _cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (np.floor(x / self.cell_m).astype(np.int64) + self._OFF,
                np.floor(y / self.cell_m).astype(np.int64) + self._OFF)

    def add(self, x: float, y: float) -> None:
        cx, cy = self._cells(np.array([x]), np.array([y]))
        key = cx[0] * 2**31 + cy[0]
        i = int(np.searchsorted(self.keys, key, side="right"))
        self.keys = np.insert(self.keys, i, key)
        self.xy = np.insert(self.xy, i, [x, y], axis=0)

    def apart(self, xy: np.ndarray, apart_m: float) -> np.ndarray:
        """Bool per candidate: every placed person at least ``apart_m`` (<= cell_m) away."""
        n = xy.shape[0]
        if self.keys.size == 0:
            return np.ones(n, dtype=bool)
        cx, cy = self._cells(xy[:, 0], xy[:, 1])
        d = np.arange(-1, 2)
        keys = (cx[:, None, None] + d[None, :, None]) * 2**31 + (cy[:, None, None] + d[None, None, :])
        keys = keys.reshape(n, 9)
        lo = np.searchsorted(self.keys, keys.ravel(), side="left")
        hi = np.searchsorted(self.keys, keys.ravel(), side="right")
        counts = hi - lo
        total = int(counts.sum())
        if total == 0:
            return np.ones(n, dtype=bool)
        cand = np.repeat(np.arange(n * 9) // 9, counts)
        member = np.repeat(lo, counts) + (np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts))
        dist = np.hypot(xy[cand, 0] - self.xy[member, 0], xy[cand, 1] - self.xy[member, 1])
        near = np.zeros(n, dtype=bool)
        near[cand[~(dist >= apart_m)]] = True
        return ~near


def _candidate_cells_of(grid, region: Polygon | None) -> np.ndarray:
    rc = np.argwhere(grid.free)
    if region is not None and rc.size:
        xy = grid.points_from_cells(rc)
        rc = rc[shapely.contains_xy(region, xy[:, 0], xy[:, 1])]
    return rc


def _candidate_cells(field: BlockedField, region: Polygon | None) -> np.ndarray:
    """(row, col) of the free cells whose centre lies in ``region`` (all free cells if None)."""
    return _candidate_cells_of(field.grid, region)


def _place(
    field: BlockedField,
    regions: tuple[Polygon, ...],
    region_of: np.ndarray,
    start_xy: np.ndarray,
    cfg: SimConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Initial poses [N, 3]: uniform in the person's region (or anywhere free), on free space, at
    least ``min_start_distance_m`` from the robot start, not overlapping each other if possible."""
    n = region_of.size
    pose = np.zeros((n, 3))
    if n == 0:
        return pose
    grid = field.grid
    res = grid.resolution_m
    size = np.array([cfg.person_length_m, cfg.person_width_m])
    clear_m = person_clear_radius_m(cfg)
    apart_m = float(np.hypot(*size))  # centres this far apart: rectangles cannot overlap
    cells = {r: _candidate_cells(field, regions[r] if r >= 0 else None) for r in np.unique(region_of)}
    start = np.asarray(start_xy, dtype=np.float64).reshape(2)
    placed = _Placed(apart_m)  # "apart from everyone placed" in time independent of the crowd
    for i in range(n):
        r = int(region_of[i])
        rc = cells[r]
        where = f"people region {r}" if r >= 0 else "the map"
        if rc.shape[0] == 0:
            raise ScenarioError(f"{where} has no free cell to place a person on")
        chosen = None
        fallback = None
        for batch in range(2 * _PLACE_BATCHES):
            pick = rc[rng.integers(0, rc.shape[0], size=_PLACE_BATCH)]
            jitter = rng.random((_PLACE_BATCH, 2))
            g = np.stack([pick[:, 1] + jitter[:, 0], pick[:, 0] + jitter[:, 1]], axis=1)
            xy = grid.world_from_grid(g)
            yaw = rng.uniform(-math.pi, math.pi, size=_PLACE_BATCH)
            ok = ~discs_hit_blocked(field, xy, clear_m)
            ok &= np.hypot(xy[:, 0] - start[0], xy[:, 1] - start[1]) >= cfg.min_start_distance_m
            if r >= 0:
                ok &= shapely.contains_xy(regions[r], xy[:, 0], xy[:, 1])
            if not ok.any():
                continue
            if fallback is None:
                fallback = np.flatnonzero(ok)[0], xy, yaw
            if i > 0:
                apart = ok & placed.apart(xy, apart_m)
                if apart.any():
                    j = int(np.flatnonzero(apart)[0])
                    chosen = (xy[j, 0], xy[j, 1], yaw[j])
                    break
            else:
                j = int(np.flatnonzero(ok)[0])
                chosen = (xy[j, 0], xy[j, 1], yaw[j])
                break
            if batch >= _PLACE_BATCHES:  # crowded: accept an overlap with another person
                break
        if chosen is None and fallback is not None:
            j, xy, yaw = fallback
            chosen = (xy[j, 0], xy[j, 1], yaw[j])
        if chosen is None:
            raise ScenarioError(
                f"cannot place a person in {where}: no free spot {cfg.min_start_distance_m} m from the robot "
                f"start fits a {cfg.person_length_m} x {cfg.person_width_m} m rectangle (res {res} m)"
            )
        pose[i] = chosen
        placed.add(float(chosen[0]), float(chosen[1]))
    return pose
