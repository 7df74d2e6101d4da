"""Where the robot can stand to see a set of cells (Alg. 2 line 6, Sec. 7.1.4; eq. (5)).

Alg. 2 sends the robot to "the closest point of non-seen points"; a robot can only stand on a
C-space cell and can only monitor what its laser sees from there. A standpoint chosen by distance
alone lies across a wall from a thin sliver of unseen cells (a slot beside a cabinet): the robot
reaches it and sees nothing. Here a standpoint for a set of cells is a C-space cell that **sees**
some of them, with the visibility model perception uses (``common.perception.visibility``: a
360 deg sweep, range ``r_v``, walls occlude, the free range interpolated between beams).

Visibility is symmetric for a sweep cast on the static map, so the cells that see a cell g are
the cells g's own sweep sees: ``Viewsheds.seers`` casts synthetic sweeps (``common.raycast``, exact
against the blocked squares) from a few cells of the group, spread by farthest-point sampling,
and evaluates perception's rule only at the candidate standpoints (``cast_region``).

A standpoint is searched within ``standpoint_range_m`` of the group (capped at r_v): far enough
for a room, near enough that the robot's 720 beams land a cell apart (at 0.05 m cells that is
5.7 m), so that a cell in line of sight is not lost between two beams.

The robot does not stop on a standpoint: it stops where its follower's goal tolerance puts it, up to
``stop_radius_m`` short, on the side it comes from. A view that holds only at the exact cell (up a
0.2 m gap beside a box) is lost 0.25 m away, and the robot drives there for nothing. So a standpoint
sees a cell when the cell is seen from the standpoint **and** from each C-space cell of the stopping
disc around it (the centre and 8 points on its rim): the view the robot has wherever it stops.
``stop_radius_m = 0`` is the exact cell's view.

``TriedStandpoints`` is the "not tried" of Alg. 2, one rule for every strategy: a visited
standpoint rules out every C-space cell within ``tried_radius_m`` of it (a disc), since a robot
arriving within the goal tolerance of a standpoint sees from anywhere in that disc.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from common.errors import ConfigError
from common.geometry import Pose2D
from common.grid import GridMap
from common.perception.visibility import cast_region
from common.raycast import BlockedField, StaticCaster
from common.scan import LaserScan

__all__ = ["StandpointConfig", "TriedStandpoints", "Viewsheds", "farthest_point_sample"]

_SEERS_MEMO = 256  # answers of `Viewsheds.seers` kept (then the memo starts again), count


@dataclass(frozen=True)
class StandpointConfig:
    standpoint_range_m: float = 5.0  # a standpoint is this far at most from the cells it sees (<= r_v), m
    tried_radius_m: float = 0.5  # a visited standpoint rules out C-space cells this close to it, m
    beams: int = 720  # beams of a synthetic sweep (the robot laser's count), count
    samples: int = 12  # cells of a group that sweeps are cast from (farthest-point spread), count
    # the robot stops within this of a standpoint (the followers' goal tolerance): a standpoint sees
    # what is seen from all of that disc; 0 = from the standpoint cell only, m
    stop_radius_m: float = 0.25

    def __post_init__(self) -> None:
        for name in ("standpoint_range_m", "tried_radius_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"standpoints.{name} must be a positive number, got {v!r}")
        v = self.stop_radius_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"standpoints.stop_radius_m must be a non-negative number, got {v!r}")
        for name in ("beams", "samples"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"standpoints.{name} must be an integer >= 1, got {v!r}")


def farthest_point_sample(cells_rc: np.ndarray, k: int, *, first: int = 0) -> np.ndarray:
    """Indices of up to ``k`` cells of ``cells_rc`` spread over the set: greedy farthest-point
    sampling from ``cells_rc[first]`` (deterministic; ties go to the lowest index)."""
    pts = np.asarray(cells_rc, dtype=np.float64).reshape(-1, 2)
    n = pts.shape[0]
    if n <= k:
        return np.arange(n)
    out = [int(first)]
    d2 = ((pts - pts[first]) ** 2).sum(axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d2))
        if d2[i] <= 0.0:
            break
        out.append(i)
        d2 = np.minimum(d2, ((pts - pts[i]) ** 2).sum(axis=1))
    return np.asarray(out, dtype=np.int64)


class Viewsheds:
    """Perception's visibility (``cast_region``) of synthetic sweeps cast on the static map, from
    a standpoint's stopping disc (the C-space cells of it; without ``cspace``, the cell alone)."""

    def __init__(
        self, grid: GridMap, *, visibility_range_m: float, cfg: StandpointConfig,
        cspace: np.ndarray | None = None,
    ) -> None:
        self._grid = grid
        self._cspace = None if cspace is None else np.asarray(cspace, dtype=bool)
        rim = _disc_rim_offsets(cfg.stop_radius_m / grid.resolution_m) if cspace is not None else ()
        self._offsets = np.asarray(rim, dtype=np.int64).reshape(-1, 2)  # (drow, dcol) of the rim, [K, 2]
        self._cfg = cfg
        self._seers_memo: dict[bytes, np.ndarray] = {}  # the last answers of `seers` (a pure cache)
        self._range_m = float(visibility_range_m)
        self._search_m = min(float(cfg.standpoint_range_m), self._range_m)
        self._caster = StaticCaster(BlockedField.from_grid(grid))
        inc = 2.0 * math.pi / cfg.beams
        self._angle_min = -math.pi
        self._inc = inc
        a = self._angle_min + inc * np.arange(cfg.beams) - grid.origin_yaw_rad
        self._dirs_g = np.stack([np.cos(a), np.sin(a)], axis=1)

    @property
    def samples(self) -> int:
        """How many cells of a group `seers` casts sweeps from (at most)."""
        return self._cfg.samples

    @property
    def search_range_m(self) -> float:
        """How far from a group its standpoints are searched, metres."""
        return self._search_m

    def region(self, cell_rc: tuple[int, int], *, range_m: float | None = None):
        """What a 360 deg sweep from the centre of ``cell_rc`` sees (perception's rule), lazily."""
        rng = self._range_m if range_m is None else float(range_m)
        grid = self._grid
        xy = grid.points_from_cells(np.array([cell_rc], dtype=np.int64))[0]
        g = grid.grid_from_world(xy.reshape(1, 2))[0]
        res = grid.resolution_m
        ranges = self._caster.cast_cells(g, self._dirs_g, rng / res + 2.0) * res
        ranges[ranges > rng + res] = np.inf
        scan = LaserScan(
            stamp_s=0.0,
            angle_min_rad=self._angle_min,
            angle_increment_rad=self._inc,
            ranges_m=ranges.astype(np.float32),
            range_min_m=0.0,
            range_max_m=rng + res,
        )
        return cast_region(scan, Pose2D(float(xy[0]), float(xy[1]), 0.0), grid=grid, range_m=rng)

    def _in_cspace(self, cells_rc: np.ndarray) -> np.ndarray:
        """bool [N]: which (row, col) cells are C-space cells of the map (False off the map)."""
        h, w = self._cspace.shape
        r, c = cells_rc[:, 0], cells_rc[:, 1]
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = np.zeros(cells_rc.shape[0], dtype=bool)
        out[ok] = self._cspace[r[ok], c[ok]]
        return out

    def _stops(self, rc: tuple[int, int]) -> list[tuple[int, int]]:
        """The C-space cells of the rim of ``rc``'s stopping disc (not ``rc`` itself)."""
        if self._offsets.shape[0] == 0:
            return []
        rim = np.asarray(rc, dtype=np.int64) + self._offsets
        return [(int(r), int(c)) for r, c in rim[self._in_cspace(rim)]]

    def seen_from(self, standpoint_rc: tuple[int, int], cells_rc: np.ndarray) -> np.ndarray:
        """bool [M]: which cells the sweeps from ``standpoint_rc``'s stopping disc all see (within r_v)."""
        cells = np.asarray(cells_rc, dtype=np.int64).reshape(-1, 2)
        if cells.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        rc = (int(standpoint_rc[0]), int(standpoint_rc[1]))
        seen = self.region(rc).contains_cells(cells)
        for stop in self._stops(rc):
            if not seen.any():
                break
            seen[seen] = self.region(stop).contains_cells(cells[seen])
        return seen

    def seers(self, group_rc: np.ndarray, candidates_rc: np.ndarray, *, near_rc=None) -> np.ndarray:
        """int [K]: how many of the group's sample cells each candidate sees (0: none), within the
        search range -- a candidate seeing more samples sees more of the group.

        Sweeps are cast from ``cfg.samples`` cells of the group spread by farthest-point sampling,
        the first one nearest ``near_rc`` (the robot), so that a thin group is sampled end to end.
        """
        group = np.asarray(group_rc, dtype=np.int64).reshape(-1, 2)
        cand = np.asarray(candidates_rc, dtype=np.int64).reshape(-1, 2)
        out = np.zeros(cand.shape[0], dtype=np.int64)
        if group.shape[0] == 0 or cand.shape[0] == 0:
            return out
        first = 0
        if near_rc is not None:
            first = int(np.argmin(((group - np.asarray(near_rc).reshape(1, 2)) ** 2).sum(axis=1)))
        # the answer depends on the static map, the group, the candidates and the first sample only:
        # a planner cut off by people asks the same question every step while it waits
        head = b"%d,%d,%d|" % (group.shape[0], cand.shape[0], first)
        key = hashlib.blake2b(head + group.tobytes() + cand.tobytes(), digest_size=16).digest()
        hit = self._seers_memo.get(key)
        if hit is not None:
            return hit.copy()
        out = self._seers(group, cand, first, out)
        if len(self._seers_memo) >= _SEERS_MEMO:
            self._seers_memo.clear()
        self._seers_memo[key] = out.copy()
        return out

    def _seers(self, group: np.ndarray, cand: np.ndarray, first: int, out: np.ndarray) -> np.ndarray:
        search_cells = self._search_m / self._grid.resolution_m
        for i in farthest_point_sample(group, self._cfg.samples, first=first):
            src = group[i]
            d = cand - src
            near = np.flatnonzero(d[:, 0] ** 2 + d[:, 1] ** 2 <= search_cells**2)
            if near.size == 0:
                continue
            region = self.region((int(src[0]), int(src[1])), range_m=self._search_m)
            sees = region.contains_cells(cand[near])
            if self._offsets.shape[0] and sees.any():  # and from each stopping disc
                idx = np.flatnonzero(sees)
                rim = (cand[near[idx]][:, None, :] + self._offsets[None, :, :]).reshape(-1, 2)
                stop = self._in_cspace(rim)
                rim_sees = np.ones(rim.shape[0], dtype=bool)
                rim_sees[stop] = region.contains_cells(rim[stop])
                sees[idx] = rim_sees.reshape(idx.size, -1).all(axis=1)
            out[near] += sees
        return out


def _disc_rim_offsets(radius_cells: float) -> tuple[tuple[int, int], ...]:
    """(drow, dcol) of 8 compass points at ``radius_cells`` (rounded to cells; none below one cell)."""
    k = float(radius_cells)
    if round(k) < 1:
        return ()
    out = []
    for i in range(8):
        a = i * math.pi / 4.0
        d = (round(k * math.sin(a)), round(k * math.cos(a)))
        if d != (0, 0) and d not in out:
            out.append(d)
    return tuple(out)


class TriedStandpoints:
    """Alg. 2's "not tried", as discs: every C-space cell within ``radius_m`` of a visited goal."""

    def __init__(self, shape: tuple[int, int], *, resolution_m: float, radius_m: float) -> None:
        self._shape = (int(shape[0]), int(shape[1]))
        self._k = max(0, math.floor(float(radius_m) / float(resolution_m) + 1e-9))
        self._mask = np.zeros(self._shape[0] * self._shape[1], dtype=bool)

    @property
    def flat(self) -> np.ndarray:
        """bool [H*W]: the tried cells (the array itself: read it, do not write it)."""
        return self._mask

    def mark(self, rc: tuple[int, int]) -> None:
        """The cell ``rc`` and every cell within the radius of it were tried."""
        h, w = self._shape
        r, c, k = int(rc[0]), int(rc[1]), self._k
        r0, r1, c0, c1 = max(0, r - k), min(h, r + k + 1), max(0, c - k), min(w, c + k + 1)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        disc = (rr - r) ** 2 + (cc - c) ** 2 <= k * k
        self._mask[(rr[disc] * w + cc[disc]).ravel()] = True
        self._mask[r * w + c] = True

    def reset(self) -> None:
        self._mask[:] = False
