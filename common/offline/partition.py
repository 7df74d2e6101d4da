"""Scenario partition with FMM (paper Sec. 6.1, Alg. 1, Fig. 8; partition sizes of Sec. 7.1.2).

Alg. 1, as implemented here:

- lines 2-7 (``find_partition_points``): repeatedly take the maximum ``v_p`` of D'_so at ``x_p``,
  record ``x_p`` and set D'_so to zero on every cell whose centre lies within ``v_p`` of ``x_p``.
  The paper writes a square window ``x_p ± v_p``; we zero the *disc* of radius ``v_p``: that disc is
  exactly the obstacle-free ball around ``x_p`` (``v_p`` is the distance to the nearest obstacle),
  whereas the corners of the square reach ``sqrt(2) v_p`` and can cross a thin wall and suppress
  the source of the room behind it. The paper's ``while any(D') > 0`` would place thousands of
  tiny sources in the last cells along the walls; we stop when the maximum is below
  ``min_clearance_m`` (the planner uses the robot radius: a partition point is a place where the
  robot can stand). Cells left below the floor are still assigned by lines 8-9.
- line 8 (``label_partitions``): one FMM travel time from all partition points at once with the
  speed ``F = D_so`` (``skfmm.travel_time``, blocked cells masked), so wavefronts run fast in open
  space and meet in doors and narrow passages.
- line 9: the partition of a cell is the source whose wavefront reached it. skfmm returns only
  the arrival time, so each cell points to its 4-neighbour of smallest arrival time (itself if none
  is strictly smaller; sources are roots) and pointer jumping (``parent = parent[parent]``,
  ~log2(chain length) vectorised rounds) finds the root. Chains are strictly decreasing in time, so
  there are no cycles, and every partition is 4-connected (a chain of 4-neighbours links each cell
  to its ``x_p``). Free cells the wavefront cannot reach - a free 4-connected component holding no
  partition point (e.g. a pocket too narrow for the robot) - get the label -1.

Per partition (Sec. 7.1.2, after eq. (4)): ``cell_counts`` = |x_t|; ``d_max_m`` = Euclidean distance
from ``x_p`` to the farthest cell centre of the partition; ``d_min_m`` = the partition's inner
radius: the distance from ``x_p`` to the nearest cell of the partition that borders (4-neighbour)
a cell outside it (another partition, a blocked cell or the map edge). Every cell closer to
``x_p`` than ``d_min_m`` belongs to the partition, and ``d_min_m <= d_max_m``. (The paper's "closest
point of the partition" would trivially be ``x_p`` itself.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import skfmm
from scipy import ndimage

from common.cells import nonzero_rc
from common.errors import ConfigError
from common.grid import GridMap

_BLOCK = 32  # side (cells) of the blocks whose maxima speed up Alg. 1's find_max


@dataclass(frozen=True, eq=False)
class Partitioning:
    """The partitions P of the scenario (Alg. 1 output)."""

    labels: np.ndarray  # int32 [H, W]: partition index of each cell, -1 on non-free / unreachable cells
    points_rc: np.ndarray  # int64 [P, 2]: partition points x_p as (row, col)
    points_xy: np.ndarray  # float64 [P, 2]: partition points x_p in world metres (cell centres)
    v_p_m: np.ndarray  # float64 [P]: D_so at x_p, metres
    cell_counts: np.ndarray  # int64 [P]: number of cells |x_t| of each partition
    d_min_m: np.ndarray  # float64 [P]: inner radius (see module docstring), metres
    d_max_m: np.ndarray  # float64 [P]: distance from x_p to the farthest cell, metres

    @property
    def n_partitions(self) -> int:
        return int(self.points_rc.shape[0])


def find_partition_points(
    d_so_m: np.ndarray, *, resolution_m: float, min_clearance_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Alg. 1 lines 2-7: partition points ``x_p`` (int64 [P, 2], row/col) and ``v_p`` (float64 [P]).

    Points come in decreasing ``v_p`` order; the loop stops when max D'_so < ``min_clearance_m``.
    The global maximum is found through per-block maxima, refreshed only where a disc was zeroed.
    """
    if not (math.isfinite(min_clearance_m) and min_clearance_m > 0):
        raise ConfigError(f"min_clearance_m must be a positive number, got {min_clearance_m!r}")
    d = np.asarray(d_so_m, dtype=np.float64)
    h, w = d.shape
    b = _BLOCK
    nbr, nbc = -(-h // b), -(-w // b)
    work = np.zeros((nbr * b, nbc * b), dtype=np.float64)
    work[:h, :w] = np.where(d >= min_clearance_m, d, 0.0)
    block_max = work.reshape(nbr, b, nbc, b).max(axis=(1, 3))
    points: list[tuple[int, int]] = []
    values: list[float] = []
    while True:
        k = int(np.argmax(block_max))
        br, bc = divmod(k, nbc)
        v = float(block_max[br, bc])
        if not v >= min_clearance_m:
            break
        sub = work[br * b : (br + 1) * b, bc * b : (bc + 1) * b]
        sr, sc = divmod(int(np.argmax(sub)), b)
        r, c = br * b + sr, bc * b + sc
        points.append((r, c))
        values.append(v)
        # Line 6: zero the disc of radius v_p (cell centres within v_p of x_p).
        rad = v / resolution_m
        n = math.floor(rad)
        r0, r1 = max(r - n, 0), min(r + n + 1, h)
        c0, c1 = max(c - n, 0), min(c + n + 1, w)
        dr = (np.arange(r0, r1) - r)[:, None]
        dc = (np.arange(c0, c1) - c)[None, :]
        win = work[r0:r1, c0:c1]
        win[dr * dr + dc * dc <= rad * rad] = 0.0
        work[r, c] = 0.0
        b0r, b1r = r0 // b, (r1 - 1) // b + 1
        b0c, b1c = c0 // b, (c1 - 1) // b + 1
        blk = work[b0r * b : b1r * b, b0c * b : b1c * b]
        block_max[b0r:b1r, b0c:b1c] = blk.reshape(b1r - b0r, b, b1c - b0c, b).max(axis=(1, 3))
    return np.asarray(points, dtype=np.int64).reshape(-1, 2), np.asarray(values, dtype=np.float64)


def upwind_steps(time: np.ndarray) -> np.ndarray:
    """intp [H, W]: the flat-index step from each cell to its 4-neighbour of smallest ``time``, 0
    when none is strictly smaller (self first, then up, down, left, right: the first minimum wins,
    as ``np.argmin`` over that stack of five, without building it: on a 3M-cell map the stack took
    120 MB and its strided argmin half a second). Cells outside the map count as ``inf``."""
    h, w = time.shape
    tp = np.full((h + 2, w + 2), np.inf)
    tp[1:-1, 1:-1] = time
    best = time.copy()
    step = np.zeros((h, w), dtype=np.intp)
    for nb, d in ((tp[:-2, 1:-1], -w), (tp[2:, 1:-1], w), (tp[1:-1, :-2], -1), (tp[1:-1, 2:], 1)):
        better = nb < best
        np.copyto(best, nb, where=better)
        step[better] = d
    return step


def label_partitions(
    d_so_m: np.ndarray, free: np.ndarray, points_rc: np.ndarray, *, resolution_m: float, order: int = 2
) -> np.ndarray:
    """Alg. 1 lines 8-9: the label (index into ``points_rc``) of each cell, int32 [H, W].

    -1 on blocked cells and on free cells no wavefront reaches (see module docstring).
    """
    free = np.asarray(free, dtype=bool)
    h, w = free.shape
    labels = np.full((h, w), -1, dtype=np.int32)
    pts = np.asarray(points_rc, dtype=np.int64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return labels
    src_flat = pts[:, 0] * w + pts[:, 1]
    passable = free & (np.asarray(d_so_m) > 0)
    phi = np.ones((h, w), dtype=np.float64)
    phi.flat[src_flat] = -1.0
    speed = np.where(passable, d_so_m, 1.0)
    t = skfmm.travel_time(
        np.ma.MaskedArray(phi, mask=~passable), speed, dx=float(resolution_m), order=order
    )
    reached = ~np.ma.getmaskarray(t) & passable
    time = np.ma.filled(t, np.inf).astype(np.float64)
    time[~reached] = np.inf
    time.flat[src_flat] = -1.0  # sources are the unique minima (skfmm gives them |T| > 0)

    # Upwind parent: the 4-neighbour of smallest arrival time; self first, so a neighbour wins only
    # when strictly earlier -> chains strictly decrease -> no cycles.
    step = upwind_steps(time)
    idx = np.arange(h * w, dtype=np.intp)
    parent = idx + step.ravel()
    parent[~reached.ravel()] = idx[~reached.ravel()]
    while True:
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    root_label = np.full(h * w, -1, dtype=np.int32)
    root_label[src_flat] = np.arange(pts.shape[0], dtype=np.int32)
    labels = root_label[parent].reshape(h, w)
    labels[~reached] = -1
    stray = reached & (labels < 0)
    if stray.any():  # a reached cell whose chain ends at a non-source minimum (FMM round-off only)
        _, (ir, ic) = ndimage.distance_transform_edt(~(labels >= 0), return_indices=True)
        labels[stray] = labels[ir[stray], ic[stray]]
    return labels


def partition_stats(
    labels: np.ndarray, points_rc: np.ndarray, *, resolution_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``cell_counts`` (int64), ``d_min_m`` and ``d_max_m`` (float64), each [P] (module docstring)."""
    pts = np.asarray(points_rc, dtype=np.int64).reshape(-1, 2)
    n = pts.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    index = np.arange(n)
    rr, cc = nonzero_rc(labels >= 0)
    lab = labels[rr, cc]
    counts = np.bincount(lab, minlength=n).astype(np.int64)
    dist = np.hypot(rr - pts[lab, 0], cc - pts[lab, 1]) * resolution_m
    d_max = np.asarray(ndimage.maximum(dist, lab, index), dtype=np.float64).reshape(n)
    lp = np.pad(labels, 1, constant_values=-2)
    centre = lp[1:-1, 1:-1]
    border = (
        (lp[:-2, 1:-1] != centre)
        | (lp[2:, 1:-1] != centre)
        | (lp[1:-1, :-2] != centre)
        | (lp[1:-1, 2:] != centre)
    )
    on_border = border[rr, cc]
    d_min = np.asarray(ndimage.minimum(dist[on_border], lab[on_border], index), dtype=np.float64).reshape(n)
    return counts, d_min, d_max


def partition_scenario(
    grid: GridMap, d_so_m: np.ndarray, *, min_clearance_m: float, order: int = 2
) -> Partitioning:
    """Alg. 1: split the free space of ``grid`` into partitions, given D_so (``static_distance_m``)."""
    res = float(grid.resolution_m)
    points_rc, v_p = find_partition_points(d_so_m, resolution_m=res, min_clearance_m=min_clearance_m)
    labels = label_partitions(d_so_m, grid.free, points_rc, resolution_m=res, order=order)
    counts, d_min, d_max = partition_stats(labels, points_rc, resolution_m=res)
    points_xy = grid.points_from_cells(points_rc) if len(points_rc) else np.zeros((0, 2))
    for a in (labels, points_rc, points_xy, v_p, counts, d_min, d_max):
        a.setflags(write=False)
    return Partitioning(labels, points_rc, points_xy, v_p, counts, d_min, d_max)
