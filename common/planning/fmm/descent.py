"""The descent of the travel time T from the robot to the goal (paper Sec. 7.2.2, Fig. 14(b)).

Steps of ``step_cells`` along -grad T, the gradient bilinearly interpolated from central differences
at the cell centres (a masked neighbour is left out: one-sided difference, so walls and obstacle
discs do not distort the direction). A continuous step is kept only if it lands on an unmasked cell
without cutting the corner of a masked one and lowers T; otherwise the step goes to the lowest of the
8 neighbours (no corner cutting either). T strictly decreases, and every non-source cell of an FMM
solution has a lower neighbour, so the descent always ends at the source. The loop runs over path
steps (sequential by nature), never over the cells of the map; it reads only a 4x4 patch of T per
step.

The arrays of the descent may be a window of the map: ``Td``/``valid`` cover rows ``row0`` .. and
columns ``col0`` .. of the map; every coordinate stays in map cells (cells outside are invalid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.cells import nonzero_rc
from common.errors import GoalUnreachable, PlanningError, StartOccupied
from common.grid import GridMap

START_SEARCH_M = 1.0  # a masked start is moved to the nearest unmasked cell within this distance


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


def _eval(Td: np.ndarray, valid: np.ndarray, gx: float, gy: float, row0: int = 0, col0: int = 0,
          memo: list | None = None) -> tuple[float, float, float] | None:
    """Bilinear T and grad T (per cell) at grid point (gx=col, gy=row); None if no valid corner.

    ``memo`` (a descent's own list) keeps the last 4x4 patch: half-cell steps mostly stay in it."""
    u, v = gx - 0.5, gy - 0.5  # coordinates in cell-centre units
    c_base, r_base = math.floor(u), math.floor(v)
    fu, fv = u - c_base, v - r_base
    key = (r_base - 1 - row0, c_base - 1 - col0)  # patch rows r_base-1 .. r_base+2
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


def search_box(grid: GridMap, r: int, c: int) -> tuple[int, int, int, int]:
    """Map rows r0:r1, cols c0:c1 searched for a passable start (within START_SEARCH_M)."""
    h, w = grid.shape
    k = math.ceil(START_SEARCH_M / grid.resolution_m) + 1
    return max(r - k, 0), min(r + k + 1, h), max(c - k, 0), min(c + k + 1, w)


def _nearest_valid_start(
    valid: np.ndarray, grid: GridMap, start_xy: np.ndarray, r: int, c: int, row0: int = 0, col0: int = 0
) -> tuple[int, int]:
    """The unmasked cell (map indices) nearest to the start within START_SEARCH_M; (-1, -1) if none."""
    r0, r1, c0, c1 = search_box(grid, r, c)
    h, w = valid.shape
    r0, r1 = max(r0 - row0, 0), min(r1 - row0, h)  # to array indices
    c0, c1 = max(c0 - col0, 0), min(c1 - col0, w)
    if r0 >= r1 or c0 >= c1:
        return -1, -1
    rr, cc = nonzero_rc(valid[r0:r1, c0:c1])
    if rr.size == 0:
        return -1, -1
    cells = np.stack([rr + (r0 + row0), cc + (c0 + col0)], axis=1)
    d = np.hypot(*(grid.points_from_cells(cells) - start_xy).T)
    i = int(np.argmin(d))
    if d[i] > START_SEARCH_M:
        return -1, -1
    return int(cells[i, 0]), int(cells[i, 1])


def resample(points: np.ndarray, spacing: float) -> np.ndarray:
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
class Reads:
    """What a descent looked at: its cells (map indices) and the start search box, if searched."""

    cells: list = field(default_factory=list)  # (gx, gy) of every accepted point, map grid units
    box: tuple[int, int, int, int] | None = None  # map rows r0:r1, cols c0:c1 of the start search


def descend(Td: np.ndarray, valid: np.ndarray, row0: int, col0: int, start_xy, *, grid: GridMap,
            step_cells: float, max_steps: int | None, speed: np.ndarray | None, reads: Reads | None = None
            ) -> np.ndarray:
    """`descend_path` on a window (``Td``/``valid`` start at map row ``row0``, column ``col0``)."""
    if not (math.isfinite(step_cells) and 0 < step_cells <= 1.0):
        raise PlanningError(f"step_cells must be in (0, 1], got {step_cells!r}")
    hw, ww = Td.shape
    h, w = grid.shape
    start = np.asarray(start_xy, dtype=np.float64).reshape(2)
    g = grid.grid_from_world(start[None])[0]
    r, c = math.floor(g[1]), math.floor(g[0])
    prefix: list[np.ndarray] = []
    if not (0 <= r - row0 < hw and 0 <= c - col0 < ww and valid[r - row0, c - col0]):
        if reads is not None:
            reads.box = search_box(grid, r, c)
        rn, cn = _nearest_valid_start(valid, grid, start, r, c, row0, col0)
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
    ev = _eval(Td, valid, gx, gy, row0, col0, memo)
    cur = ev[0] if ev is not None else float(Td[r - row0, c - col0])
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
                if _move_ok(valid, r - row0, c - col0, rn - row0, cn - col0):
                    ev_n = _eval(Td, valid, nx, ny, row0, col0, memo)
                    if ev_n is not None and ev_n[0] < cur:
                        gx, gy, r, c, cur, ev = nx, ny, rn, cn, ev_n[0], ev_n
                        moved = True
        if not moved:  # discrete fallback: the lowest 8-neighbour (or own centre) below the current T
            ra, ca = r - row0, c - col0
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
            r, c, cur = br + row0, bc + col0, best
            gx, gy = c + 0.5, r + 0.5
            ev = _eval(Td, valid, gx, gy, row0, col0, memo)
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
    return resample(world, float(grid.resolution_m))


def descend_path(
    T: np.ma.MaskedArray,
    start_xy: np.ndarray | tuple[float, float],
    *,
    grid: GridMap,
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
    return descend(Td, valid, 0, 0, start_xy, grid=grid, step_cells=step_cells, max_steps=max_steps,
                   speed=speed)

