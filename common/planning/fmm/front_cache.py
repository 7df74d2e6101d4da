"""Front reuse: the front of the latest banded plan, kept for the next plan to the same goal (Sec. 7.2.2).

The planner replans every period towards a goal that mostly stays; between two plans the speed
changes only near the people. `reuse_bound` gives the travel time below which the kept front is
still exact for the new speed, and `reuse` descends on it when the descent reads only cells below
that bound: the same path and cost as a fresh front, bit for bit. A `FrontCache` holds the one front;
its owner is the planner that plans the paths (`PlannerStage`), so nothing is kept between missions
or shared between planners of one process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common import state_codec as sc
from common.cells import nonzero_rc
from common.errors import PlanningError
from common.grid import GridMap
from common.planning.fmm.descent import Reads, descend
from common.planning.fmm.window import band_ok

Window = tuple[int, int, int, int]  # map rows r0:r1, cols c0:c1
Corridor = tuple[int, int, np.ndarray]  # map row, col of the mask's first cell, bool mask
FrontKey = tuple  # (map shape, resolution, goal cell, order)
Reused = tuple[np.ndarray, np.ma.MaskedArray, tuple[int, int], np.ndarray, float]  # + valid, tau


@dataclass(frozen=True, eq=False)
class Front:
    """A front computed: T is exact for ``F`` (its window of the map) where ``valid``."""

    key: FrontKey
    win: Window  # map rows r0:r1, cols c0:c1 of F
    F: np.ndarray  # the window's speed (a private copy)
    box_rc: tuple[int, int]  # map (row, col) of T's first cell
    Td: np.ndarray  # T on its box, inf where not valid
    valid: np.ndarray  # bool, same shape as Td
    # a corridor front: T is exact for F kept only in the corridor; a later plan reuses it for the
    # new speed kept in the same corridor while the corridor of the new speed lies within it (`within`)
    corridor: Corridor | None = None


class FrontCache:
    """The front of the latest banded `plan_path` of one planner (at most one front)."""

    def __init__(self) -> None:
        self.front: Front | None = None

    def matching(self, key: FrontKey) -> Front | None:
        """The kept front when it was computed for ``key`` (same map, goal cell and order), else None."""
        front = self.front
        return front if front is not None and front.key == key else None

    def keep(self, front: Front) -> None:
        self.front = front

    def clear(self) -> None:
        self.front = None

    # -- snapshots (services/runtime/checkpoint.py) -----------------------------------------------------
    def state(self) -> dict:
        """The kept front as plain data: its key, window, speed, box, T, valid mask and corridor."""
        f = self.front
        if f is None:
            return {"front": None}
        shape, res, goal, order = f.key
        corridor = None if f.corridor is None else [int(f.corridor[0]), int(f.corridor[1]), f.corridor[2]]
        return {"front": {"shape": list(shape), "resolution_m": res, "goal": list(goal), "order": order,
                          "win": list(f.win), "F": f.F, "box_rc": list(f.box_rc), "Td": f.Td,
                          "valid": f.valid, "corridor": corridor}}

    def restore(self, state: dict, where: str = "fronts") -> None:
        """Back to a `state` (a `StateError` for one of the wrong layout)."""
        if not isinstance(state, dict) or "front" not in state:
            raise sc.StateError(f"{where}: expected a map with a front (or nil)")
        f = state["front"]
        if f is None:
            self.clear()
            return
        where = f"{where}.front"
        shape = _ints(sc.sequence(f, "shape", where), f"{where}.shape", 2)
        goal = _ints(sc.sequence(f, "goal", where), f"{where}.goal", 2)
        key = (shape, sc.number(f, "resolution_m", where), goal, sc.integer(f, "order", where))
        win = _ints(sc.sequence(f, "win", where), f"{where}.win", 4)
        F = sc.array(f, "F", where, np.float64, (win[1] - win[0], win[3] - win[2]))
        box = _ints(sc.sequence(f, "box_rc", where), f"{where}.box_rc", 2)
        Td = sc.array(f, "Td", where, np.float64, 2)
        valid = sc.array(f, "valid", where, np.bool_, Td.shape)
        corridor = None
        if f.get("corridor") is not None:
            c = sc.sequence(f, "corridor", where)
            if not (len(c) == 3 and type(c[0]) is int and type(c[1]) is int):
                raise sc.StateError(f"{where}.corridor: expected [row, col, mask]")
            corridor = (c[0], c[1], sc.array({"mask": c[2]}, "mask", f"{where}.corridor", np.bool_, 2))
        self.keep(Front(key, win, F, box, Td, valid, corridor))


def _ints(v, where: str, n: int) -> tuple[int, ...]:
    if not (isinstance(v, list) and len(v) == n and all(type(x) is int for x in v)):
        raise sc.StateError(f"{where}: expected {n} integers")
    return tuple(v)


def in_corridor(F: np.ndarray, win: Window, corridor: Corridor) -> np.ndarray:
    """The window speed ``F`` (map rows win[0]:win[1], cols win[2]:win[3]) kept in the corridor only."""
    return np.where(corridor_on(win, corridor), F, 0.0)


def corridor_on(win: Window, corridor: Corridor) -> np.ndarray:
    """Bool on the window ``win`` of the map: its cells in the corridor."""
    q0, p0, mask = corridor
    return values_in(mask, (q0, q0 + mask.shape[0], p0, p0 + mask.shape[1]), win) > 0


_NBHD = 2  # a cell's FMM value depends on cells up to 2 away along the axes (2nd-order stencil)


def within(mask: np.ndarray, win: Window, corridor: Corridor) -> bool:
    """Whether every cell of ``mask`` (bool, on the window ``win`` of the map) is in the corridor."""
    return not bool(np.any(mask & ~corridor_on(win, corridor)))


def values_in(F: np.ndarray, win: Window, region: Window) -> np.ndarray:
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


def reuse_bound(front: Front, win: Window, F: np.ndarray) -> float:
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
    changed = values_in(front.F, front.win, region) != values_in(F, win, region)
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


def reuse(front: Front, win: Window, F: np.ndarray, start: np.ndarray, *, grid: GridMap,
          speed: np.ndarray) -> Reused | None:
    """(points, T, box, valid, tau) from the kept front when it is exact where the descent reads; else
    None (a PlanningError of the descent is raised when the descent read only exact cells)."""
    tau = reuse_bound(front, win, F)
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
    reads = Reads()
    try:
        pts = descend(front.Td, valid, br, bc, start, grid=grid, step_cells=0.5, max_steps=None, speed=speed,
                      reads=reads)
        err = None
    except PlanningError as exc:
        pts, err = None, exc
    # A caught exception kept in a local makes a cycle (this frame -> err -> its traceback -> this frame)
    # that holds every array of the frame until the cyclic GC runs: tens of MB per miss on `large`.
    if not band_ok(reads, F > 0, valid, br - n0, bc - m0, n0, m0):
        err = None
        return None
    if err is not None:
        try:
            raise err
        finally:
            err = None
    return pts, np.ma.MaskedArray(front.Td, mask=~valid), (br - n0, bc - m0), valid, tau

