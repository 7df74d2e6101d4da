"""Geometry the high-level planner (Sec. 7.1) asks of the grid: the robot's source cell, travel
times D_r from it (Alg. 2 line 6), sums up the partition tree (eq. 2-4) and who hides what (eq. 5)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.cells import nonzero_rc
from common.planning.fmm.band import BandRun, BandSchedule, Widen, grow_band

_SOURCE_SEARCH_M = 2.0  # radius searched for a passable source cell when the robot's cell has F = 0


@dataclass(frozen=True, eq=False)
class Occluders:
    """The visible moving obstacles as discs (eq. 5: what they hide is worth waiting for)."""

    xy: np.ndarray  # float [M, 2], metres
    radii_m: np.ndarray  # float [M], metres

    @classmethod
    def of(cls, xy, radii_m) -> Occluders:
        if xy is None:
            return cls(np.zeros((0, 2)), np.zeros(0))
        return cls(
            np.asarray(xy, dtype=np.float64).reshape(-1, 2), np.asarray(radii_m, dtype=np.float64).reshape(-1)
        )

    def hide(self, cells_xy: np.ndarray, eye_xy) -> np.ndarray:
        """bool [K]: whether the segment eye -> cell passes within an obstacle's radius."""
        return occluded(np.asarray(cells_xy, dtype=np.float64).reshape(-1, 2), eye_xy, self.xy, self.radii_m)


def source_cell(grid: Any, robot_xy: np.ndarray, passable: np.ndarray) -> tuple[int, int] | None:
    """The robot's cell, or the nearest passable cell within 2 m when the robot's cell has F = 0."""
    h, w = passable.shape
    rc = grid.cells_from_points(np.asarray(robot_xy, dtype=np.float64).reshape(1, 2))[0]
    r, c = int(np.clip(rc[0], 0, h - 1)), int(np.clip(rc[1], 0, w - 1))
    if passable[r, c]:
        return (r, c)
    k = max(1, math.ceil(_SOURCE_SEARCH_M / float(grid.resolution_m)))
    r0, r1, c0, c1 = max(0, r - k), min(h, r + k + 1), max(0, c - k), min(w, c + k + 1)
    rr, cc = nonzero_rc(passable[r0:r1, c0:c1])
    if rr.size == 0:
        return None
    i = int(np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2))
    return (int(rr[i] + r0), int(cc[i] + c0))


def occluded(cells_xy: np.ndarray, eye_xy, occ_xy: np.ndarray, occ_r: np.ndarray) -> np.ndarray:
    """For each cell, whether the segment eye -> cell passes within an occluder's radius."""
    if occ_xy.shape[0] == 0 or cells_xy.shape[0] == 0:
        return np.zeros(cells_xy.shape[0], dtype=bool)
    eye = np.asarray(eye_xy, dtype=np.float64).reshape(1, 1, 2)
    d = cells_xy[:, None, :] - eye  # [K, 1, 2]
    q = occ_xy[None, :, :] - eye  # [1, M, 2]
    t = np.clip((q * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)  # [K, M]
    closest = eye + t[..., None] * d
    dist = np.hypot(*(closest - occ_xy[None, :, :]).transpose(2, 0, 1))
    return (dist <= occ_r[None, :]).any(axis=1)


def sum_to_root(parent: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Per node, the sum of ``value`` over the node and all its tree ancestors (pointer jumping)."""
    acc = np.asarray(value, dtype=np.float64).copy()
    p = parent.copy()
    while True:
        has = p >= 0
        if not has.any():
            return acc
        new_acc = acc.copy()
        new_acc[has] += acc[p[has]]
        new_p = p.copy()
        new_p[has] = p[p[has]]
        acc, p = new_acc, new_p


def travel_time_at(
    speed: np.ndarray, src_rc: tuple[int, int], cand_flat: np.ndarray, *, resolution_m: float
) -> np.ndarray:
    """D_r (``skfmm.travel_time``, dx = resolution, F <= 0 masked) at ``cand_flat``; inf where not reached.

    Narrow band that grows: a cell with D_r < t is at most t * max(F) metres from the robot, so the FMM
    runs on the window of that radius with ``narrow = t`` and is exact for every cell it reaches. t
    starts at 2x the straight-line time to the nearest candidate at the mean speed and doubles until a
    candidate is reached (on the whole map, still banded, once the window would cover half of it;
    without band if that band reaches none). Candidates beyond the band come back inf: only the
    nearest one is exact, which is all `plan_goal` reads (an argmin).
    """
    w = speed.shape[1]
    cr, cc = np.divmod(cand_flat, w)
    pos = speed > 0
    f_max = float(speed.max())
    f_mean = float(speed[pos].mean())
    d0 = float(np.min(np.hypot(cr - src_rc[0], cc - src_rc[1]))) * resolution_m

    def judge(run: BandRun) -> np.ndarray | Widen:
        # banded on the whole map too: the nearest candidate within the band has its exact D_r and
        # every other is farther (a whole-map run cost 200 ms on `large`); none within: no band
        out = at_cells(run.T, run.box, cr, cc)
        if np.isfinite(out).any() or (run.whole and run.t <= 0):
            return out
        return Widen(0.0 if run.whole else 2.0 * run.t)

    schedule = BandSchedule(reach=1.0, speed_bound=f_max, pad_cells=2, whole_share=0.5)
    first = Widen(2.0 * (d0 + 2.0 * resolution_m) / f_mean)
    return grow_band(speed, src_rc, resolution_m=resolution_m, schedule=schedule, first=first, judge=judge,
                     source_at="centre")


def at_cells(
    T: np.ma.MaskedArray, box: tuple[int, int, int, int], cr: np.ndarray, cc: np.ndarray
) -> np.ndarray:
    """T (computed on map rows r0:r1, cols c0:c1) at the map cells (cr, cc); inf outside or masked."""
    r0, r1, c0, c1 = box
    out = np.full(cr.shape, np.inf)
    inside = (cr >= r0) & (cr < r1) & (cc >= c0) & (cc < c1)
    if inside.any():
        vals = T[cr[inside] - r0, cc[inside] - c0]
        data = np.ma.getdata(vals).astype(np.float64)
        data[np.ma.getmaskarray(vals)] = np.inf
        out[inside] = data
    return out
