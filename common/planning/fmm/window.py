"""The low-level plan in one window of the map: a narrow band that grows, then the descent (Sec. 7.2.2).

The FMM runs from the goal on the box the band can reach (`band.grow_band`), the band growing until
the descent read no cell the band left out: the path is then the one of a run on the whole window, at
a fraction of the cost (the front stops near the robot instead of filling the window).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from common.cells import nonzero_rc
from common.errors import PlanningError
from common.grid import GridMap
from common.planning.fmm.band import BandRun, BandSchedule, Widen, grow_band
from common.planning.fmm.descent import START_SEARCH_M, Reads, descend, search_box
from common.planning.fmm.travel_time import travel_time

READ_RADIUS = 3  # the descent reads T within 3 cells of its accepted points (4x4 patch + a candidate step)
BAND_SLACK = 1.05  # a band that holds the start is widened to this times T there, plus a few cells
_GUESS = 1.2  # first band: this times the straight-line distance over the mean speed
_GROWTH = 1.6  # a band that was not enough grows by this factor
_REACH = 1.1  # box radius: 1.1 x the band times the maximum speed (+ 4 cells): exact with margin
_PAD_CELLS = 4
_WHOLE_SHARE = 0.6  # a box with 60 % of the window's cells runs on the whole window

WindowPlan = tuple[np.ndarray, np.ma.MaskedArray, tuple[int, int]]  # points, T on its box, box offset


def band_ok(reads: Reads, passable: np.ndarray, valid: np.ndarray, r0: int, c0: int, row0: int, col0: int
             ) -> bool:
    """True when no cell the descent read is passable but left out by the band.

    ``passable`` covers the plan window (map offset row0, col0), ``valid`` the band's FMM box (window
    offset r0, c0). Then every cell the descent read has the T and validity of a run without band,
    so the path is the same.
    """
    hw, ww = passable.shape
    hb, wb = valid.shape
    parts = []
    if reads.cells:
        pc = np.floor(np.asarray(reads.cells, dtype=np.float64)).astype(np.intp)  # (col, row), map cells
        off = np.arange(-READ_RADIUS, READ_RADIUS + 1)
        rr = pc[:, 1, None, None] - row0 + off[None, :, None]
        cc = pc[:, 0, None, None] - col0 + off[None, None, :]
        rr, cc = np.broadcast_arrays(rr, cc)
        parts.append((rr.ravel(), cc.ravel()))
    if reads.box is not None:
        b0, b1, b2, b3 = reads.box
        ra, rb, ca, cb = max(b0 - row0, 0), min(b1 - row0, hw), max(b2 - col0, 0), min(b3 - col0, ww)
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


def exhausted(T: np.ma.MaskedArray, passable: np.ndarray) -> bool:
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


def start_cut_off(
    F: np.ndarray, goal_w: np.ndarray, start: np.ndarray, *, grid: GridMap, row0: int, col0: int
) -> bool:
    """True when the descent in the window ``F`` (map offset row0, col0) cannot start: no cell of the goal's
    4-connected component of F > 0 is the start cell or lies within START_SEARCH_M of the start.

    Every cell an FMM run (or a reused front) in the window reaches is in that component, so
    `descend` would then raise (GoalUnreachable or StartOccupied) however the run is banded.
    """
    lab, _ = ndimage.label(F > 0)
    gid = lab[int(goal_w[0]), int(goal_w[1])]
    if gid == 0:
        return False
    hw, ww = F.shape
    g = grid.grid_from_world(start[None])[0]
    r, c = math.floor(g[1]), math.floor(g[0])
    if 0 <= r - row0 < hw and 0 <= c - col0 < ww and lab[r - row0, c - col0] == gid:
        return False
    r0, r1, c0, c1 = search_box(grid, r, c)
    r0, r1 = max(r0 - row0, 0), min(r1 - row0, hw)
    c0, c1 = max(c0 - col0, 0), min(c1 - col0, ww)
    if r0 >= r1 or c0 >= c1:
        return True
    rr, cc = nonzero_rc(lab[r0:r1, c0:c1] == gid)
    if rr.size == 0:
        return True
    cells = np.stack([rr + (r0 + row0), cc + (c0 + col0)], axis=1)
    d = np.hypot(*(grid.points_from_cells(cells) - start).T)
    return not float(d.min()) <= START_SEARCH_M


def window_plan(F: np.ndarray, src: np.ndarray, start: np.ndarray, *, grid: GridMap, row0: int, col0: int,
                narrow: float, order: int, speed: np.ndarray, band: bool, t_hint: float | None = None
                ) -> WindowPlan:
    """(points, T on its box, box offset in the window) for the plan window ``F`` (map offset row0, col0).

    With ``band`` (and no explicit ``narrow``) the FMM runs with a narrow band on the box the band can
    reach (cells with T <= t lie within t * max(F) of the goal), t growing until the descent read no
    cell the band left out. The first band comes from ``t_hint`` (T at the start in the previous
    front of the same goal) when known, else from a guess; a guessed band on the whole window runs
    without band (a miss would cost a second run of the same size).
    """
    res = float(grid.resolution_m)
    if narrow > 0 or not band:
        T = travel_time(F, src, resolution_m=res, narrow=narrow, order=order)
        Td = np.ma.getdata(T).astype(np.float64, copy=False)
        valid = ~np.ma.getmaskarray(T) & np.isfinite(Td)
        pts = descend(Td, valid, row0, col0, start, grid=grid, step_cells=0.5, max_steps=None, speed=speed)
        return pts, T, (0, 0)
    passable = F > 0
    f_pos = F[passable]
    if f_pos.size == 0:
        travel_time(F, src, resolution_m=res, order=order)  # raises GoalUnreachable
    f_max, f_min, f_mean = float(f_pos.max()), float(f_pos.min()), float(f_pos.mean())
    s_rc = grid.cells_from_points(start[None])[0] - (row0, col0)
    d = float(np.hypot(*(s_rc - src))) * res
    slack = 8.0 * res / f_min  # T over a few cells anywhere
    known = t_hint is not None and math.isfinite(t_hint) and t_hint > 0  # is T at the start known?

    def judge(run: BandRun) -> WindowPlan | Widen:
        nonlocal known
        r0, c0 = run.box[0], run.box[2]
        need = None  # the band the start asks for, when it is wider than this run's
        if run.t > 0:
            sr, sc = int(s_rc[0]) - r0, int(s_rc[1]) - c0
            if 0 <= sr < run.valid.shape[0] and 0 <= sc < run.valid.shape[1] and run.valid[sr, sc]:
                known = True
                want = BAND_SLACK * float(run.Td[sr, sc]) + slack
                # the start is in, maybe not all that the descent reads: the descent tells (below);
                # widening at once cost a second run of the same size whenever T at the start had
                # grown by a few per cent since the hint
                need = want if want > run.t else None
        reads = Reads()
        try:
            pts = descend(run.Td, run.valid, row0 + r0, col0 + c0, start, grid=grid, step_cells=0.5,
                          max_steps=None, speed=speed, reads=reads)
            err = None
        except PlanningError as exc:
            pts, err = None, exc
        if run.t <= 0 or band_ok(reads, passable, run.valid, r0, c0, row0, col0) or (
            run.whole and exhausted(run.T, passable)
        ):  # an exhausted front on the whole window is the run without band, bit for bit
            if err is not None:
                try:
                    raise err
                finally:
                    err = None  # no reference cycle frame -> err -> traceback -> frame (see `reuse`)
            return pts, run.T, (r0, c0)
        err = None
        # the band left out cells the descent needs: widen to what the start asks for, else grow
        t_next = need if need is not None else 0.0 if run.whole else _GROWTH * run.t
        return Widen(t_next, exact_on_whole=not known)

    # first band: from T at the start in the previous front (same goal), else a guess
    t0 = BAND_SLACK * t_hint + slack if known else _GUESS * (d + 4.0 * res) / f_mean
    schedule = BandSchedule(reach=_REACH, speed_bound=f_max, pad_cells=_PAD_CELLS, whole_share=_WHOLE_SHARE)
    return grow_band(F, src, resolution_m=res, schedule=schedule, first=Widen(t0, exact_on_whole=not known),
                     judge=judge, order=order)
