"""FMM paths of the low-level planner (paper Sec. 7.2.2, Fig. 14(b)).

The wavefront is propagated from the goal over the velocity map F of eq. (6) (``velocity_map``) with
scikit-fmm (``skfmm.travel_time``); the path is the descent of the resulting travel time T from the
robot to the goal. Because F grows with the distance to the static obstacles, the descent keeps to
the middle of free space and around dense dynamic areas.

Descent: steps of ``step_cells`` along -grad T, the gradient bilinearly interpolated from central
differences at the cell centres (a masked neighbour is left out: one-sided difference, so walls and
obstacle discs do not distort the direction). A continuous step is kept only if it lands on an
unmasked cell without cutting the corner of a masked one and lowers T; otherwise the step goes to the
lowest of the 8 neighbours (no corner cutting either). T strictly decreases, and every non-source cell
of an FMM solution has a lower neighbour, so the descent always ends at the source. The loop runs
over path steps (sequential by nature), never over the cells of the map; it reads only a 4x4 patch
of T per step.

T's unit: with ``resolution_m`` the cell side, T = metres / F. F is not a speed in m/s (D_so + n + 1),
so T is a planning cost, named ``_s`` by convention only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import skfmm
from scipy import ndimage

from common.cells import nonzero_rc
from common.errors import GoalUnreachable, PlanningError, StartOccupied

START_SEARCH_M = 1.0  # a masked start is moved to the nearest unmasked cell within this distance


def travel_time(
    speed: np.ndarray,
    source_rc: np.ndarray | tuple[int, int],
    *,
    resolution_m: float,
    narrow: float = 0.0,
    order: int = 2,
) -> np.ma.MaskedArray:
    """T [H, W] from the source cell(s) with ``skfmm.travel_time`` over ``speed`` (F of eq. (6)).

    ``phi`` is 1 everywhere and -1 on the source cells. Cells with zero speed, and cells that the
    front cannot reach, come back masked. ``narrow`` is scikit-fmm's narrow band in travel-time units
    (T's units): the front stops once T exceeds it and farther cells are masked; 0 = the whole map.
    ``order`` is the FMM order: 2 (default) keeps straight paths within ~0.3 cell of the line, 1 drifts
    ~0.7 cell on diagonals; their run times on a 1000x750 map are about the same.
    Source cells with zero speed are dropped; if none is left, GoalUnreachable.
    """
    F = np.asarray(speed, dtype=np.float64)
    if F.ndim != 2:
        raise PlanningError(f"speed must be a 2-D array, got shape {F.shape}")
    if not (math.isfinite(narrow) and narrow >= 0):
        raise PlanningError(f"narrow must be a finite number >= 0, got {narrow!r}")
    src = np.asarray(source_rc, dtype=np.intp).reshape(-1, 2)
    h, w = F.shape
    inside = (src[:, 0] >= 0) & (src[:, 0] < h) & (src[:, 1] >= 0) & (src[:, 1] < w)
    src = src[inside]
    src = src[F[src[:, 0], src[:, 1]] > 0]
    if src.shape[0] == 0:
        raise GoalUnreachable("the goal cell is outside the map or impassable (zero speed)")
    phi = np.ones((h, w), dtype=np.float64)
    phi[src[:, 0], src[:, 1]] = -1.0
    blocked = ~(F > 0)
    phi = np.ma.MaskedArray(phi, mask=blocked)
    T = skfmm.travel_time(phi, np.where(blocked, 1.0, F), dx=float(resolution_m), order=order,
                          narrow=float(narrow))
    T = np.ma.MaskedArray(T, copy=False)
    T.mask = np.ma.getmaskarray(T) | blocked
    return T


def travel_time_s(speed: np.ndarray, source_rc: Any, *, resolution_m: float, narrow_s: float | None = None,
                  order: int = 2) -> np.ma.MaskedArray:
    """Alias of `travel_time` with the name of docs/contracts.md (``narrow_s=None`` = whole map)."""
    return travel_time(speed, source_rc, resolution_m=resolution_m, narrow=narrow_s or 0.0, order=order)


# -- descent -------------------------------------------------------------------------------------
# The arrays of the descent may be a window of the map: ``Td``/``valid`` cover rows ``or_`` .. and
# columns ``oc`` .. of the map; every coordinate stays in map cells (cells outside are invalid).

def _patch(Td: np.ndarray, valid: np.ndarray, r0: int, c0: int) -> tuple[list, list]:
    """4x4 patch of T and of validity starting at (r0, c0) (array indices), invalid outside."""
    h, w = Td.shape
    if r0 >= 0 and r0 + 4 <= h and c0 >= 0 and c0 + 4 <= w:
        return Td[r0:r0 + 4, c0:c0 + 4].tolist(), valid[r0:r0 + 4, c0:c0 + 4].tolist()
    t = np.zeros((4, 4))
    v = np.zeros((4, 4), dtype=bool)
    ra, rb, ca, cb = max(r0, 0), min(r0 + 4, h), max(c0, 0), min(c0 + 4, w)
    if ra < rb and ca < cb:
        t[ra - r0:rb - r0, ca - c0:cb - c0] = Td[ra:rb, ca:cb]
        v[ra - r0:rb - r0, ca - c0:cb - c0] = valid[ra:rb, ca:cb]
    return t.tolist(), v.tolist()


def _eval(Td: np.ndarray, valid: np.ndarray, gx: float, gy: float, or_: int = 0, oc: int = 0,
          memo: list | None = None) -> tuple[float, float, float] | None:
    """Bilinear T and grad T (per cell) at grid point (gx=col, gy=row); None if no valid corner.

    ``memo`` (a descent's own list) keeps the last 4x4 patch: half-cell steps mostly stay in it."""
    u, v = gx - 0.5, gy - 0.5  # coordinates in cell-centre units
    c_base, r_base = math.floor(u), math.floor(v)
    fu, fv = u - c_base, v - r_base
    key = (r_base - 1 - or_, c_base - 1 - oc)  # patch rows r_base-1 .. r_base+2
    if memo is not None and memo and memo[0] == key:
        t, ok = memo[1], memo[2]
    else:
        t, ok = _patch(Td, valid, key[0], key[1])
        if memo is not None:
            memo[:] = (key, t, ok)
    # the four corners (rows r_base, r_base + 1; columns c_base, c_base + 1), unrolled in the order
    # of the loop they replace: (1, 1), (1, 2), (2, 1), (2, 2) of the patch
    t0, t1, t2, t3 = t
    ok0, ok1, ok2, ok3 = ok
    wr1, wr2, wc1, wc2 = 1.0 - fv, fv, 1.0 - fu, fu
    tw = tsum = gxs = gys = 0.0
    wgt = wr1 * wc1
    if ok1[1] and wgt > 0.0:
        tc = t1[1]
        left, right = ok1[0], ok1[2]
        if left and right:
            dc = 0.5 * (t1[2] - t1[0])
        elif right:
            dc = t1[2] - tc
        elif left:
            dc = tc - t1[0]
        else:
            dc = 0.0
        down, up = ok0[1], ok2[1]
        if down and up:
            dr = 0.5 * (t2[1] - t0[1])
        elif up:
            dr = t2[1] - tc
        elif down:
            dr = tc - t0[1]
        else:
            dr = 0.0
        tw += wgt
        tsum += wgt * tc
        gxs += wgt * dc
        gys += wgt * dr
    wgt = wr1 * wc2
    if ok1[2] and wgt > 0.0:
        tc = t1[2]
        left, right = ok1[1], ok1[3]
        if left and right:
            dc = 0.5 * (t1[3] - t1[1])
        elif right:
            dc = t1[3] - tc
        elif left:
            dc = tc - t1[1]
        else:
            dc = 0.0
        down, up = ok0[2], ok2[2]
        if down and up:
            dr = 0.5 * (t2[2] - t0[2])
        elif up:
            dr = t2[2] - tc
        elif down:
            dr = tc - t0[2]
        else:
            dr = 0.0
        tw += wgt
        tsum += wgt * tc
        gxs += wgt * dc
        gys += wgt * dr
    wgt = wr2 * wc1
    if ok2[1] and wgt > 0.0:
        tc = t2[1]
        left, right = ok2[0], ok2[2]
        if left and right:
            dc = 0.5 * (t2[2] - t2[0])
        elif right:
            dc = t2[2] - tc
        elif left:
            dc = tc - t2[0]
        else:
            dc = 0.0
        down, up = ok1[1], ok3[1]
        if down and up:
            dr = 0.5 * (t3[1] - t1[1])
        elif up:
            dr = t3[1] - tc
        elif down:
            dr = tc - t1[1]
        else:
            dr = 0.0
        tw += wgt
        tsum += wgt * tc
        gxs += wgt * dc
        gys += wgt * dr
    wgt = wr2 * wc2
    if ok2[2] and wgt > 0.0:
        tc = t2[2]
        left, right = ok2[1], ok2[3]
        if left and right:
            dc = 0.5 * (t2[3] - t2[1])
        elif right:
            dc = t2[3] - tc
        elif left:
            dc = tc - t2[1]
        else:
            dc = 0.0
        down, up = ok1[2], ok3[2]
        if down and up:
            dr = 0.5 * (t3[2] - t1[2])
        elif up:
            dr = t3[2] - tc
        elif down:
            dr = tc - t1[2]
        else:
            dr = 0.0
        tw += wgt
        tsum += wgt * tc
        gxs += wgt * dc
        gys += wgt * dr
    if tw <= 0.0:
        return None
    return tsum / tw, gxs / tw, gys / tw


_NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 0), (0, 1), (1, -1), (1, 0), (1, 1))


def _move_ok(valid: np.ndarray, ra: int, ca: int, rb: int, cb: int) -> bool:
    """Cell b is valid and the segment from cell a to cell b cuts no masked corner (array indices)."""
    h, w = valid.shape
    if not (0 <= rb < h and 0 <= cb < w and valid[rb, cb]):
        return False
    if ra != rb and ca != cb:
        return bool(valid[ra, cb] and valid[rb, ca])
    return True


def _search_box(grid: Any, r: int, c: int) -> tuple[int, int, int, int]:
    """Map rows r0:r1, cols c0:c1 searched for a passable start (within START_SEARCH_M)."""
    h, w = grid.shape
    k = math.ceil(START_SEARCH_M / grid.resolution_m) + 1
    return max(r - k, 0), min(r + k + 1, h), max(c - k, 0), min(c + k + 1, w)


def _nearest_valid_start(
    valid: np.ndarray, grid: Any, start_xy: np.ndarray, r: int, c: int, or_: int = 0, oc: int = 0
) -> tuple[int, int]:
    """The unmasked cell (map indices) nearest to the start within START_SEARCH_M; (-1, -1) if none."""
    r0, r1, c0, c1 = _search_box(grid, r, c)
    h, w = valid.shape
    r0, r1 = max(r0 - or_, 0), min(r1 - or_, h)  # to array indices
    c0, c1 = max(c0 - oc, 0), min(c1 - oc, w)
    if r0 >= r1 or c0 >= c1:
        return -1, -1
    rr, cc = nonzero_rc(valid[r0:r1, c0:c1])
    if rr.size == 0:
        return -1, -1
    cells = np.stack([rr + (r0 + or_), cc + (c0 + oc)], axis=1)
    d = np.hypot(*(grid.points_from_cells(cells) - start_xy).T)
    i = int(np.argmin(d))
    if d[i] > START_SEARCH_M:
        return -1, -1
    return int(cells[i, 0]), int(cells[i, 1])


def _resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points at about ``spacing`` along the polyline, first and last kept exactly."""
    if points.shape[0] < 2:
        return points
    seg = np.hypot(*np.diff(points, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    if total <= 0:
        return points[:1].copy()
    n = max(math.ceil(total / spacing), 1)
    si = np.linspace(0.0, total, n + 1)
    keep = np.concatenate([[True], seg > 0])
    s, pts = s[keep], points[keep]
    return np.stack([np.interp(si, s, pts[:, 0]), np.interp(si, s, pts[:, 1])], axis=1)


@dataclass
class _Reads:
    """What a descent looked at: its cells (map indices) and the start search box, if searched."""

    cells: list = field(default_factory=list)  # (gx, gy) of every accepted point, map grid units
    box: tuple[int, int, int, int] | None = None  # map rows r0:r1, cols c0:c1 of the start search


def _descend(Td: np.ndarray, valid: np.ndarray, or_: int, oc: int, start_xy, *, grid: Any, step_cells: float,
             max_steps: int | None, speed: np.ndarray | None, reads: _Reads | None = None) -> np.ndarray:
    """`descend_path` on a window (``Td``/``valid`` start at map row ``or_``, column ``oc``)."""
    if not (math.isfinite(step_cells) and 0 < step_cells <= 1.0):
        raise PlanningError(f"step_cells must be in (0, 1], got {step_cells!r}")
    hw, ww = Td.shape
    h, w = grid.shape
    start = np.asarray(start_xy, dtype=np.float64).reshape(2)
    g = grid.grid_from_world(start[None])[0]
    r, c = math.floor(g[1]), math.floor(g[0])
    prefix: list[np.ndarray] = []
    if not (0 <= r - or_ < hw and 0 <= c - oc < ww and valid[r - or_, c - oc]):
        if reads is not None:
            reads.box = _search_box(grid, r, c)
        rn, cn = _nearest_valid_start(valid, grid, start, r, c, or_, oc)
        if rn < 0:
            passable = speed is None or (0 <= r < h and 0 <= c < w and float(np.asarray(speed)[r, c]) > 0)
            if passable and 0 <= r < h and 0 <= c < w:
                raise GoalUnreachable("the goal cannot be reached from the robot's position")
            raise StartOccupied("the robot stands on impassable cells with no passable cell within 1 m")
        prefix.append(start)
        r, c = rn, cn
        g = np.array([c + 0.5, r + 0.5])
    gx, gy = float(g[0]), float(g[1])
    memo: list = []  # the last 4x4 patch `_eval` read (Td and valid do not change during the descent)
    ev = _eval(Td, valid, gx, gy, or_, oc, memo)
    cur = ev[0] if ev is not None else float(Td[r - or_, c - oc])
    if max_steps is None:
        max_steps = int(8 * (h + w) / step_cells) + 100
    pts = [(gx, gy)]
    for _ in range(max_steps):
        moved = False
        if ev is not None:
            _, dgx, dgy = ev
            norm = math.hypot(dgx, dgy)
            if norm > 0.0:
                nx, ny = gx - step_cells * dgx / norm, gy - step_cells * dgy / norm
                rn, cn = math.floor(ny), math.floor(nx)
                if _move_ok(valid, r - or_, c - oc, rn - or_, cn - oc):
                    ev_n = _eval(Td, valid, nx, ny, or_, oc, memo)
                    if ev_n is not None and ev_n[0] < cur:
                        gx, gy, r, c, cur, ev = nx, ny, rn, cn, ev_n[0], ev_n
                        moved = True
        if not moved:  # discrete fallback: the lowest 8-neighbour (or own centre) below the current T
            ra, ca = r - or_, c - oc
            best, br, bc = cur, -1, -1
            for dr, dc in _NEIGHBOURS:
                rn, cn = ra + dr, ca + dc
                if _move_ok(valid, ra, ca, rn, cn) and Td[rn, cn] < best:
                    best, br, bc = float(Td[rn, cn]), rn, cn
            if br < 0 and (gx, gy) != (c + 0.5, r + 0.5):
                best = float(Td[ra, ca])  # cur is flat with the corners: retry from the own centre
                for dr, dc in _NEIGHBOURS:
                    rn, cn = ra + dr, ca + dc
                    if _move_ok(valid, ra, ca, rn, cn) and Td[rn, cn] < best:
                        best, br, bc = float(Td[rn, cn]), rn, cn
            if br < 0:
                break  # local minimum of T: the source
            r, c, cur = br + or_, bc + oc, best
            gx, gy = c + 0.5, r + 0.5
            ev = _eval(Td, valid, gx, gy, or_, oc, memo)
        pts.append((gx, gy))
    else:
        raise PlanningError(f"path descent did not reach the goal within {max_steps} steps")
    if (gx, gy) != (c + 0.5, r + 0.5):
        pts.append((c + 0.5, r + 0.5))  # end on the source cell centre
    if reads is not None:
        reads.cells = pts
    world = grid.world_from_grid(np.asarray(pts, dtype=np.float64))
    if prefix:
        world = np.vstack([prefix[0][None], world])
    else:
        world[0] = start
    return _resample(world, float(grid.resolution_m))


def descend_path(
    T: np.ma.MaskedArray,
    start_xy: np.ndarray | tuple[float, float],
    *,
    grid: Any,
    step_cells: float = 0.5,
    max_steps: int | None = None,
    speed: np.ndarray | None = None,
) -> np.ndarray:
    """World points float64 [N, 2] from ``start_xy`` down T to the source (the goal), ~one per cell.

    If the start cell is masked (the robot stands in an inflated obstacle disc, or just off C-space),
    the descent starts at the nearest unmasked cell within 1 m and the true start is prepended.
    If nothing is unmasked within 1 m: GoalUnreachable when ``speed`` says the start itself is
    passable (the front just did not reach it: another component, or beyond the narrow band), or
    when ``speed`` is not given; StartOccupied when the start has zero speed.
    """
    Td = np.ma.getdata(T).astype(np.float64, copy=False)
    valid = ~np.ma.getmaskarray(T) & np.isfinite(Td)
    return _descend(Td, valid, 0, 0, start_xy, grid=grid, step_cells=step_cells, max_steps=max_steps,
                    speed=speed)


# -- low-level plan: a window, a narrow band that grows, the descent -------------------------------

_READ_RADIUS = 3  # the descent reads T within 3 cells of its accepted points (4x4 patch + a candidate step)
_BAND_SLACK = 1.05  # a band that holds the start is widened to this times T there, plus a few cells
_GUESS = 1.2  # first band: this times the straight-line distance over the mean speed
_GROWTH = 1.6  # a band that was not enough grows by this factor


def _band_ok(reads: _Reads, passable: np.ndarray, valid: np.ndarray, r0: int, c0: int, or_: int, oc: int
             ) -> bool:
    """True when no cell the descent read is passable but left out by the band.

    ``passable`` covers the plan window (map offset or_, oc), ``valid`` the band's FMM box (window
    offset r0, c0). Then every cell the descent read has the T and validity of a run without band,
    so the path is the same.
    """
    hw, ww = passable.shape
    hb, wb = valid.shape
    parts = []
    if reads.cells:
        pc = np.floor(np.asarray(reads.cells, dtype=np.float64)).astype(np.intp)  # (col, row), map cells
        off = np.arange(-_READ_RADIUS, _READ_RADIUS + 1)
        rr = pc[:, 1, None, None] - or_ + off[None, :, None]
        cc = pc[:, 0, None, None] - oc + off[None, None, :]
        rr, cc = np.broadcast_arrays(rr, cc)
        parts.append((rr.ravel(), cc.ravel()))
    if reads.box is not None:
        b0, b1, b2, b3 = reads.box
        ra, rb, ca, cb = max(b0 - or_, 0), min(b1 - or_, hw), max(b2 - oc, 0), min(b3 - oc, ww)
        if ra < rb and ca < cb:
            rr, cc = np.mgrid[ra:rb, ca:cb]
            parts.append((rr.ravel(), cc.ravel()))
    for rr, cc in parts:
        inside = (rr >= 0) & (rr < hw) & (cc >= 0) & (cc < ww)
        rr, cc = rr[inside], cc[inside]
        rr, cc = rr[passable[rr, cc]], cc[passable[rr, cc]]
        rb, cb = rr - r0, cc - c0
        in_box = (rb >= 0) & (rb < hb) & (cb >= 0) & (cb < wb)
        if not in_box.all() or not valid[rb, cb].all():
            return False
    return True


@dataclass(frozen=True, eq=False)
class PathPlan:
    points_xy: np.ndarray  # float64 [N, 2] world points, start to goal, about one per cell
    cost_s: float  # T at the start (planning cost, see the module docstring)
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


def _exhausted(T: np.ma.MaskedArray, passable: np.ndarray) -> bool:
    """Whether a banded FMM run froze every cell it could reach (its heap ran empty before the band).

    The marcher pushes the unmasked 4-neighbours of every frozen cell; it stopped at the band only if
    one of them was left unfrozen. When none is (no passable masked cell next to an unmasked one), the
    run made the same pops as a run without band: the same T, bit for bit.
    """
    frozen = ~np.ma.getmaskarray(T)
    if frozen.all():
        return True
    near = np.zeros_like(frozen)
    near[1:, :] |= frozen[:-1, :]
    near[:-1, :] |= frozen[1:, :]
    near[:, 1:] |= frozen[:, :-1]
    near[:, :-1] |= frozen[:, 1:]
    return not bool(np.any(near & passable & ~frozen))


def _start_cut_off(
    F: np.ndarray, goal_w: np.ndarray, start: np.ndarray, *, grid: Any, or_: int, oc: int
) -> bool:
    """True when the descent in the window ``F`` (map offset or_, oc) cannot start: no cell of the goal's
    4-connected component of F > 0 is the start cell or lies within START_SEARCH_M of the start.

    Every cell an FMM run (or a reused front) in the window reaches is in that component, so
    `_descend` would then raise (GoalUnreachable or StartOccupied) however the run is banded.
    """
    lab, _ = ndimage.label(F > 0)
    gid = lab[int(goal_w[0]), int(goal_w[1])]
    if gid == 0:
        return False
    hw, ww = F.shape
    g = grid.grid_from_world(start[None])[0]
    r, c = math.floor(g[1]), math.floor(g[0])
    if 0 <= r - or_ < hw and 0 <= c - oc < ww and lab[r - or_, c - oc] == gid:
        return False
    r0, r1, c0, c1 = _search_box(grid, r, c)
    r0, r1 = max(r0 - or_, 0), min(r1 - or_, hw)
    c0, c1 = max(c0 - oc, 0), min(c1 - oc, ww)
    if r0 >= r1 or c0 >= c1:
        return True
    rr, cc = nonzero_rc(lab[r0:r1, c0:c1] == gid)
    if rr.size == 0:
        return True
    cells = np.stack([rr + (r0 + or_), cc + (c0 + oc)], axis=1)
    d = np.hypot(*(grid.points_from_cells(cells) - start).T)
    return not float(d.min()) <= START_SEARCH_M


def _window_plan(F: np.ndarray, src: np.ndarray, start: np.ndarray, *, grid: Any, or_: int, oc: int,
                 narrow: float, order: int, speed: np.ndarray, band: bool, t_hint: float | None = None):
    """(points, T on its box, box offset in the window) for the plan window ``F`` (map offset or_, oc).

    With ``band`` (and no explicit ``narrow``) the FMM runs with a narrow band on the box the band can
    reach (cells with T <= t lie within t * max(F) of the goal), t growing until the descent read no
    cell the band left out: the path is then the one of a run on the whole window, at a fraction of
    the cost (the front stops near the robot instead of filling the window).
    """
    res = float(grid.resolution_m)
    hw, ww = F.shape

    def run(box, t):
        r0, r1, c0, c1 = box
        sub = F if box == (0, hw, 0, ww) else np.ascontiguousarray(F[r0:r1, c0:c1])
        T = travel_time(sub, src - (r0, c0), resolution_m=res, narrow=t, order=order)
        Td = np.ma.getdata(T).astype(np.float64, copy=False)
        return T, Td, ~np.ma.getmaskarray(T) & np.isfinite(Td)

    whole = (0, hw, 0, ww)
    if narrow > 0 or not band:
        T, Td, valid = run(whole, narrow)
        pts = _descend(Td, valid, or_, oc, start, grid=grid, step_cells=0.5, max_steps=None, speed=speed)
        return pts, T, (0, 0)
    passable = F > 0
    f_pos = F[passable]
    if f_pos.size == 0:  # travel_time raises GoalUnreachable
        run(whole, 0.0)
    f_max, f_min, f_mean = float(f_pos.max()), float(f_pos.min()), float(f_pos.mean())
    s_rc = grid.cells_from_points(start[None])[0] - (or_, oc)
    d = float(np.hypot(*(s_rc - src))) * res
    slack = 8.0 * res / f_min  # T over a few cells anywhere
    known = t_hint is not None and math.isfinite(t_hint) and t_hint > 0  # is T at the start known?
    # first band: from T at the start in the previous front (same goal), else a guess; it grows as needed
    t = _BAND_SLACK * t_hint + slack if known else _GUESS * (d + 4.0 * res) / f_mean
    while True:
        rad = math.ceil(1.1 * t * f_max / res) + 4 if t > 0 else max(hw, ww)
        box = (max(0, src[0] - rad), min(hw, src[0] + rad + 1),
               max(0, src[1] - rad), min(ww, src[1] + rad + 1))
        if (box[1] - box[0]) * (box[3] - box[2]) >= 0.6 * hw * ww:
            box = whole
            if not known:
                t = 0.0  # a guessed band on the whole window may miss and cost a second run: no band
        T, Td, valid = run(box, t)
        r0, c0 = box[0], box[2]
        need = None  # the band the start asks for, when it is wider than this run's
        if t > 0:
            sr, sc = int(s_rc[0]) - r0, int(s_rc[1]) - c0
            if 0 <= sr < valid.shape[0] and 0 <= sc < valid.shape[1] and valid[sr, sc]:
                known = True
                want = _BAND_SLACK * float(Td[sr, sc]) + slack
                # the start is in, maybe not all that the descent reads: the descent tells (below);
                # widening at once cost a second run of the same size whenever T at the start had
                # grown by a few per cent since the hint
                need = want if want > t else None
        reads = _Reads()
        try:
            pts = _descend(Td, valid, or_ + r0, oc + c0, start, grid=grid, step_cells=0.5, max_steps=None,
                           speed=speed, reads=reads)
            err = None
        except PlanningError as exc:
            pts, err = None, exc
        if t <= 0 or _band_ok(reads, passable, valid, r0, c0, or_, oc) or (
            box == whole and _exhausted(T, passable)
        ):  # an exhausted front on the whole window is the run without band, bit for bit
            if err is not None:
                try:
                    raise err
                finally:
                    err = None  # no reference cycle frame -> err -> traceback -> frame (see `_from_front`)
            return pts, T, (r0, c0)
        err = None
        # the band left out cells the descent needs: widen to what the start asks for, else grow
        t = need if need is not None else 0.0 if box == whole else _GROWTH * t


# -- fresh fronts on big windows: a coarse corridor first ----------------------------------------

_CORRIDOR_MIN_CELLS = 40_000  # a fresh front on a window at least this big may run in a corridor
_CORRIDOR_BLOCK = 4  # coarse cells of 4 x 4 plan cells (0.2 m on a 0.05 m map)
_CORRIDOR_SLACK = 0.1  # coarse cells on some coarse route at most 10 % above the coarse best
_CORRIDOR_GROW = 1  # coarse cells added around the corridor
_CORRIDOR_SHARE = 0.5  # ... when it holds at most this share of the cells a banded front would flood


def corridor_mask(F: np.ndarray, src: np.ndarray, start_rc: np.ndarray, *, resolution_m: float,
                  block: int = _CORRIDOR_BLOCK, slack: float = _CORRIDOR_SLACK, grow: int = _CORRIDOR_GROW,
                  share: float = math.inf) -> np.ndarray | None:
    """Bool mask on ``F``: the cells of every coarse route from ``src`` to ``start_rc`` (cells of F)
    at most ``1 + slack`` times the best; None when the coarse front does not reach the start, or
    when the corridor holds more than ``share`` of the coarse cells a front from the goal floods
    before it reaches the start (what a banded run on the window costs, `_window_plan`).

    Coarse cells are ``block`` x ``block`` cells of F with their mean speed (a wall's cells count as
    0, so a coarse cell is passable when any of its cells is: no passage closes; a wall thinner than
    a coarse cell may open, and then the fine front in the corridor misses the start and
    `plan_path` runs the whole window; C-space walls are the wall plus the robot radius on each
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
        flood = int(np.count_nonzero(np.ma.getdata(tg)[~np.ma.getmaskarray(tg)] <= _BAND_SLACK * best))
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
        inside = ndimage.binary_dilation(inside, structure=np.ones((3, 3), dtype=bool), iterations=int(grow))
    if not inside.any() or np.count_nonzero(inside) > share * flood:
        return None
    return np.repeat(np.repeat(inside, k, axis=0), k, axis=1)[:h, :w]


def _corridor_plan(F: np.ndarray, src: np.ndarray, start: np.ndarray, *, grid: Any, or_: int, oc: int,
                   order: int, speed: np.ndarray, mask: np.ndarray | None = None):
    """`_window_plan` on the window with the speed kept only in its corridor, and the corridor (bool,
    the window's shape; ``mask`` when given, else `corridor_mask`); None when the corridor is not
    found or its front does not carry the descent (the caller then runs the whole window)."""
    if mask is None:
        s_rc = grid.cells_from_points(start[None])[0] - (or_, oc)
        mask = corridor_mask(F, src, s_rc, resolution_m=float(grid.resolution_m), share=_CORRIDOR_SHARE)
    if mask is None:
        return None
    # the FMM on the corridor's bounding box only (the same T: every cell outside has speed 0)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    sub = np.where(mask[r0:r1, c0:c1], F[r0:r1, c0:c1], 0.0)
    try:
        pts, T, (br, bc) = _window_plan(sub, src - (r0, c0), start, grid=grid, or_=or_ + r0, oc=oc + c0,
                                        narrow=0.0, order=order, speed=speed, band=False)
    except PlanningError:
        return None
    return pts, T, (br + r0, bc + c0), mask


@dataclass(frozen=True, eq=False)
class _Front:
    """The last front computed: T is exact for ``F`` (its window of the map) where ``valid``."""

    key: tuple  # (map shape, resolution, goal cell, order)
    win: tuple[int, int, int, int]  # map rows r0:r1, cols c0:c1 of F
    F: np.ndarray  # the window's speed (a private copy)
    box_rc: tuple[int, int]  # map (row, col) of T's first cell
    Td: np.ndarray  # T on its box, inf where not valid
    valid: np.ndarray  # bool, same shape as Td
    # a corridor front: (map row, col of the mask's first cell, bool mask); T is exact for F kept
    # only in the corridor; a later plan reuses it for the new speed kept in the same corridor while
    # the corridor of the new speed lies within it (`_within`)
    corridor: tuple[int, int, np.ndarray] | None = None


def _in_corridor(F: np.ndarray, win: tuple[int, int, int, int], corridor: tuple[int, int, np.ndarray]
                 ) -> np.ndarray:
    """The window speed ``F`` (map rows win[0]:win[1], cols win[2]:win[3]) kept in the corridor only."""
    return np.where(_corridor_on(win, corridor), F, 0.0)


def _corridor_on(win: tuple[int, int, int, int], corridor: tuple[int, int, np.ndarray]) -> np.ndarray:
    """Bool on the window ``win`` of the map: its cells in the corridor."""
    q0, p0, mask = corridor
    return _values_in(mask, (q0, q0 + mask.shape[0], p0, p0 + mask.shape[1]), win) > 0


_LAST_FRONT: list[_Front] = []  # at most one entry (the front of the latest plan_path with band)
_NBHD = 2  # a cell's FMM value depends on cells up to 2 away along the axes (2nd-order stencil)


def _within(mask: np.ndarray, win: tuple[int, int, int, int], corridor: tuple[int, int, np.ndarray]) -> bool:
    """Whether every cell of ``mask`` (bool, on the window ``win`` of the map) is in the corridor."""
    return not bool(np.any(mask & ~_corridor_on(win, corridor)))


def _values_in(
    F: np.ndarray, win: tuple[int, int, int, int], region: tuple[int, int, int, int]
) -> np.ndarray:
    """The window speed ``F`` (map rows win[0]:win[1], cols win[2]:win[3]) on ``region`` (map rows and
    columns, may pass the map's edge), 0 outside the window."""
    n0, n1, m0, m1 = win
    q0, q1, p0, p1 = region
    out = np.zeros((q1 - q0, p1 - p0))
    r0, r1, c0, c1 = max(n0, q0), min(n1, q1), max(m0, p0), min(m1, p1)
    if r0 < r1 and c0 < c1:
        out[r0 - q0:r1 - q0, c0 - p0:c1 - p0] = F[r0 - n0:r1 - n0, c0 - m0:c1 - m0]
    return out


_FEW_CHANGES = 2048  # up to this many changed cells, their neighbourhoods are gathered one by one


def _reuse_bound(front: _Front, win: tuple[int, int, int, int], F: np.ndarray) -> float:
    """The travel time below which the cached front is exact for the speed ``F`` on the window ``win``.

    Outside its window the speed counts as 0. Let tau be the smallest cached T within 2 cells of a cell
    whose speed changed: every cell with T < tau then has the cached value, since the FMM computes it
    from cells of smaller T only (a changed cell cannot get T < tau: its neighbours have T >= tau).
    Only the changes within 2 cells of T's box can matter, so only that region is compared; the
    minimum is taken over the changed cells' (2k+1)^2 neighbourhoods, gathered when the changes are
    few and as a separable dilation of the change mask when they are many (the same minimum).
    """
    k = _NBHD
    br, bc = front.box_rc
    hb, wb = front.Td.shape
    region = (br - k, br + hb + k, bc - k, bc + wb + k)  # T's box grown by k, map cells
    changed = _values_in(front.F, front.win, region) != _values_in(F, win, region)
    cr, cc = nonzero_rc(changed)
    if cr.size == 0:
        return math.inf
    Td = front.Td
    if cr.size <= _FEW_CHANGES:
        off = np.arange(-k, k + 1)
        rr = (cr[:, None, None] - k + off[None, :, None]).repeat(2 * k + 1, axis=2).ravel()
        cc2 = (cc[:, None, None] - k + off[None, None, :]).repeat(2 * k + 1, axis=1).ravel()
        ok = (rr >= 0) & (rr < hb) & (cc2 >= 0) & (cc2 < wb)
        return float(Td[rr[ok], cc2[ok]].min()) if ok.any() else math.inf
    # dilation by the (2k+1) x (2k+1) square, rows then columns, cropped to T's box
    rows = changed[0:hb].copy()
    for d in range(1, 2 * k + 1):
        rows |= changed[d:d + hb]
    near = rows[:, 0:wb].copy()
    for d in range(1, 2 * k + 1):
        near |= rows[:, d:d + wb]
    vals = Td[near]
    return float(vals.min()) if vals.size else math.inf


def _from_front(front: _Front, win: tuple[int, int, int, int], F: np.ndarray, start: np.ndarray, *, grid: Any,
                speed: np.ndarray):
    """(points, T, box) from the cached front when it is exact where the descent reads; else None."""
    tau = _reuse_bound(front, win, F)
    n0, n1, m0, m1 = win
    br, bc = front.box_rc
    hb, wb = front.Td.shape
    valid = front.valid & (front.Td < tau)
    # cells of the box outside the new window are not part of the new plan
    ir0, ir1 = min(max(n0 - br, 0), hb), min(max(n1 - br, 0), hb)
    ic0, ic1 = min(max(m0 - bc, 0), wb), min(max(m1 - bc, 0), wb)
    inside = np.zeros((hb, wb), dtype=bool)
    inside[ir0:ir1, ic0:ic1] = True
    valid &= inside
    reads = _Reads()
    try:
        pts = _descend(front.Td, valid, br, bc, start, grid=grid, step_cells=0.5, max_steps=None, speed=speed,
                       reads=reads)
        err = None
    except PlanningError as exc:
        pts, err = None, exc
    # A caught exception kept in a local makes a cycle (this frame -> err -> its traceback -> this frame)
    # that holds every array of the frame until the cyclic GC runs: tens of MB per miss on `large`.
    if not _band_ok(reads, F > 0, valid, br - n0, bc - m0, n0, m0):
        err = None
        return None
    if err is not None:
        try:
            raise err
        finally:
            err = None
    return pts, np.ma.MaskedArray(front.Td, mask=~valid), (br - n0, bc - m0), valid, tau


def plan_path(
    speed: np.ndarray,
    *,
    grid: Any,
    goal_xy: np.ndarray | tuple[float, float],
    start_xy: np.ndarray | tuple[float, float],
    narrow: float = 0.0,
    order: int = 2,
    window_margin_m: float | None = None,
    band: bool = True,
    corridor: bool = False,
) -> PathPlan:
    """Travel time from the goal over ``speed`` and its descent from the start; ends at ``goal_xy``.

    With ``window_margin_m``, the wavefront only runs in the box around start and goal grown by
    that margin (and by half their distance); when the start is not reached inside it, the margin
    doubles until the box covers the map. The path can then not leave the box, which costs
    optimality only when the best way around an obstacle is a detour wider than the margin.
    ``band`` (default; ignored when ``narrow`` > 0) stops the front soon after it passes the robot
    (see `_window_plan`) and reuses the previous call's front when the goal is the same and the speed
    changed only where it cannot alter what the descent reads (`_reuse_bound`): the same path and
    cost as without, T masked beyond the band. Two shortcuts give the same result as the long way:
    a window whose goal component does not come within reach of the start (`_start_cut_off`) is
    grown without running the FMM on it, and a banded front on the whole window that ran out of
    cells (`_exhausted`) is not run again without band.

    ``corridor`` (off by default; with ``band``): a fresh front on a window of at least
    `_CORRIDOR_MIN_CELLS` cells runs only in the corridor of `corridor_mask` (coarse routes within
    10 % of the coarse best) when that corridor is at most `_CORRIDOR_SHARE` of what a banded front
    would flood; later calls reuse it for the new speed in the same corridor while the corridor of
    the new speed (its coarse fronts run again) lies within the old one. When the corridor
    front does not carry the descent, the window runs whole. This is the one approximation here:
    the path is the best within the corridor (docs/paper-notes.md, Sec. 7.2.2).
    """
    goal = np.asarray(goal_xy, dtype=np.float64).reshape(2)
    start = np.asarray(start_xy, dtype=np.float64).reshape(2)
    goal_rc = grid.cells_from_points(goal[None])[0]
    s_rc = grid.cells_from_points(start[None])[0]
    res = float(grid.resolution_m)
    h, w = grid.shape
    speed = np.asarray(speed)
    margin = None if window_margin_m is None else float(window_margin_m)
    cache = band and not narrow > 0
    key = ((h, w), res, (int(goal_rc[0]), int(goal_rc[1])), int(order))
    while True:
        if margin is None:
            r0, r1, c0, c1 = 0, h, 0, w
        else:
            span = 0.5 * float(np.hypot(*(start - goal))) + margin
            m = math.ceil(span / res)
            r0, r1 = max(min(goal_rc[0], s_rc[0]) - m, 0), min(max(goal_rc[0], s_rc[0]) + m + 1, h)
            c0, c1 = max(min(goal_rc[1], s_rc[1]) - m, 0), min(max(goal_rc[1], s_rc[1]) + m + 1, w)
        covers_map = r0 == 0 and c0 == 0 and r1 == h and c1 == w
        sub = np.array(speed, dtype=np.float64) if covers_map else np.ascontiguousarray(
            speed[r0:r1, c0:c1], dtype=np.float64)  # a private copy; skfmm needs a contiguous array
        win = (int(r0), int(r1), int(c0), int(c1))
        try:
            reused, front = None, None
            big = corridor and cache and (r1 - r0) * (c1 - c0) >= _CORRIDOR_MIN_CELLS
            fresh: np.ndarray | None = None  # the corridor of the speed now, once computed
            fresh_done = False
            if cache:
                front = _LAST_FRONT[0] if _LAST_FRONT else None
                if front is not None and front.key == key:
                    corr = front.corridor
                    if corr is not None and big:
                        # a corridor front is reused only while the corridor of the speed now lies
                        # within it (it then still holds every route the new corridor holds); on a
                        # window too small for a corridor it is not reused: the window runs exact
                        fresh = corridor_mask(sub, goal_rc - (r0, c0), s_rc - (r0, c0), resolution_m=res,
                                              share=_CORRIDOR_SHARE)
                        fresh_done = True
                    if corr is None or (fresh is not None and _within(fresh, win, corr)):
                        eff = sub if corr is None else _in_corridor(sub, win, corr)
                        reused = _from_front(front, win, eff, start, grid=grid, speed=speed)
            planned = None
            if reused is None and big and not (fresh_done and fresh is None):
                # before the cut-off test: a corridor path proves the start is not cut off
                planned = _corridor_plan(sub, goal_rc - (r0, c0), start, grid=grid, or_=r0, oc=c0,
                                         order=order, speed=speed, mask=fresh)
            if reused is not None:
                pts, T, (br, bc), valid, _tau = reused
                _LAST_FRONT[:] = [_Front(key, win, eff, front.box_rc, front.Td, valid, corr)]
            elif planned is not None:  # a corridor front: later plans may reuse it (see above)
                pts, T, (br, bc), mask = planned
                Td = np.ma.getdata(T).astype(np.float64, copy=True)
                valid = ~np.ma.getmaskarray(T) & np.isfinite(Td)
                Td[~valid] = np.inf
                _LAST_FRONT[:] = [_Front(key, win, np.where(mask, sub, 0.0), (int(r0 + br), int(c0 + bc)), Td,
                                         valid, (int(r0), int(c0), mask))]
            elif (not covers_map and margin is not None and 0 <= goal_rc[0] < h and 0 <= goal_rc[1] < w
                  and speed[goal_rc[0], goal_rc[1]] > 0
                  and _start_cut_off(sub, goal_rc - (r0, c0), start, grid=grid, or_=r0, oc=c0)):
                margin *= 2.0  # the run below would fail (as the PlanningError below): skip it
                continue
            else:
                hint = None
                if front is not None and front.key == key:
                    hr, hc = int(s_rc[0]) - front.box_rc[0], int(s_rc[1]) - front.box_rc[1]
                    if 0 <= hr < front.Td.shape[0] and 0 <= hc < front.Td.shape[1]:
                        hint = float(front.Td[hr, hc])
                pts, T, (br, bc) = _window_plan(sub, goal_rc - (r0, c0), start, grid=grid, or_=r0, oc=c0,
                                                narrow=narrow, order=order, speed=speed, band=band,
                                                t_hint=hint)
                if cache:
                    Td = np.ma.getdata(T).astype(np.float64, copy=True)
                    valid = ~np.ma.getmaskarray(T) & np.isfinite(Td)
                    Td[~valid] = np.inf
                    _LAST_FRONT[:] = [_Front(key, win, sub, (int(r0 + br), int(c0 + bc)), Td, valid)]
            break
        except GoalUnreachable:
            if covers_map or margin is None:
                raise
            # the goal cell itself has zero speed: no window helps (as before: the map-wide error)
            if not (0 <= goal_rc[0] < h and 0 <= goal_rc[1] < w) or not speed[goal_rc[0], goal_rc[1]] > 0:
                raise
            margin *= 2.0
        except PlanningError:
            if covers_map or margin is None:
                raise
            margin *= 2.0
    end_rc = grid.cells_from_points(pts[-1:])[0]
    if np.array_equal(end_rc, goal_rc):
        pts[-1] = goal
    else:
        pts = np.vstack([pts, goal[None]])
    box_r, box_c = r0 + br, c0 + bc
    hb, wb = T.shape
    Tm = np.ma.getmaskarray(T)
    sr, sc = s_rc[0] - box_r, s_rc[1] - box_c
    if 0 <= sr < hb and 0 <= sc < wb and not Tm[sr, sc]:
        cost = float(T[sr, sc])
    else:
        rc = grid.cells_from_points(pts[1:2])[0] if pts.shape[0] > 1 else s_rc
        rr, cc = rc[0] - box_r, rc[1] - box_c
        cost = float(np.ma.getdata(T)[rr, cc]) if 0 <= rr < hb and 0 <= cc < wb else math.inf
    return PathPlan(points_xy=pts, cost_s=cost, _t_box=T, _box_rc=(box_r, box_c), _shape=(h, w))
