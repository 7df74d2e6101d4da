"""Exact ray casting on a static grid map: the blocked cell squares as a distance field
(``BlockedField``) and beams cast against them (``StaticCaster``).

Pure geometry on the known static map, shared by the simulated laser (``common.sim.laser``) and by
the planner's visibility of standpoints (``common.planning.standpoints``), which must not depend
on the simulator.

Each iteration every beam takes the longer of two *safe* steps: a sphere-tracing step of
``f - sqrt(2)`` cells on the Euclidean distance field (``f`` = distance from the current cell's
centre to the nearest blocked centre, so no blocked square is reached), and a "row step" along
the beam's major axis to where it leaves its current row (or column), or to the face of the first
blocked cell of that row when it comes first (precomputed free runs). The hit is therefore exact
(to ~1e-5 cells): no corner is cut and no thin wall jumped. Beams still running after
``_SPHERE_ITERS`` iterations finish with an exact chunked cell traversal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from common.grid import GridMap

SQRT2 = math.sqrt(2.0)
_SQUARE_MARGIN_CELLS = 1.4143  # f - sqrt(2): a lower bound on the distance to any blocked square
_CROSS_EPS_CELLS = 1e-6  # a grid step ends this far inside the next cell, cells
_SNAP_DIR = 1e-5  # direction components below this are taken as 0
_SPHERE_ITERS = 40  # vectorised sphere-tracing iterations before the exact chunked traversal
_COMPACT_EVERY = 8  # iterations between removals of finished beams
_MARCH_CHUNK = 64  # cell boundaries per axis per chunk of the exact traversal


def _grid_exit_cells(ox, oy, dx: np.ndarray, dy: np.ndarray, w: int, h: int) -> np.ndarray:
    """Distance (cells) along each direction from (ox, oy) inside the box [0, w] x [0, h] to its edge."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (w - ox) / dx, np.where(dx < 0, -ox / dx, np.inf))
        ty = np.where(dy > 0, (h - oy) / dy, np.where(dy < 0, -oy / dy, np.inf))
    return np.minimum(tx, ty)


def free_runs(edt_cells: np.ndarray) -> np.ndarray:
    """int32 [4, H2 * W2]: from each cell of the padded field, the number of cells to the first
    blocked one going +x, -x, +y, -y (0 on a blocked cell). The padded ring is blocked, so every
    run ends inside the array."""
    blocked = edt_cells <= 0.0

    def forward(b: np.ndarray) -> np.ndarray:  # runs towards increasing column index
        n = b.shape[1]
        cols = np.arange(n)
        nxt = np.where(b, cols, n)
        nxt = np.minimum.accumulate(nxt[:, ::-1], axis=1)[:, ::-1]
        return nxt - cols

    def backward(b: np.ndarray) -> np.ndarray:
        cols = np.arange(b.shape[1])
        prev = np.maximum.accumulate(np.where(b, cols, -1), axis=1)
        return cols - prev

    runs = np.stack([forward(blocked), backward(blocked), forward(blocked.T).T, backward(blocked.T).T])
    return runs.reshape(4, -1).astype(np.int32)


def _inverse(d: np.ndarray) -> np.ndarray:
    """1/d, a huge positive value for d == 0 (that axis then never limits a step)."""
    zero = np.abs(d) < 1e-15
    return np.where(zero, 1e30, 1.0 / np.where(zero, 1.0, d))


@dataclass(frozen=True, eq=False)
class BlockedField:
    """The static map in grid coordinates, with a distance field for fast queries.

    ``edt_cells[r + 1, c + 1]`` is the distance (cells) from the centre of cell (r, c)
    to the centre of the nearest blocked cell; 0 on blocked cells and on the
    one-cell ring around the grid, which stands for "outside = blocked".
    """

    grid: GridMap
    edt_cells: np.ndarray  # float64 [H + 2, W + 2]

    @classmethod
    def from_grid(cls, grid: GridMap) -> BlockedField:
        h, w = grid.shape
        padded = np.zeros((h + 2, w + 2), dtype=bool)
        padded[1:-1, 1:-1] = grid.free
        edt = distance_transform_edt(padded).astype(np.float64)
        edt.setflags(write=False)
        return cls(grid=grid, edt_cells=edt)

    @property
    def resolution_m(self) -> float:
        return self.grid.resolution_m

    def to_grid(self, points_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 2) -> continuous grid coordinates (gx = col, gy = row), in cells."""
        g = self.grid.grid_from_world(points_xy)
        return g[:, 0], g[:, 1]

    def yaw_in_grid_rad(self, yaw_rad: np.ndarray | float) -> np.ndarray:
        return np.asarray(yaw_rad, dtype=np.float64) - self.grid.origin_yaw_rad

    def flat_index(self, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """Index into ``edt_cells.ravel()`` of the cell holding each grid point (outside -> ring)."""
        h2, w2 = self.edt_cells.shape
        c = np.clip(gx + 1.0, 0.0, w2 - 0.5).astype(np.intp)
        r = np.clip(gy + 1.0, 0.0, h2 - 0.5).astype(np.intp)
        return r * w2 + c

    def cell_values(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``edt_cells`` at integer grid cells (row, col), cells outside the grid -> 0."""
        h2, w2 = self.edt_cells.shape
        r = np.clip(rows + 1, 0, h2 - 1)
        c = np.clip(cols + 1, 0, w2 - 1)
        return self.edt_cells[r, c]

    def clearance_lower_bound_cells(self, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """A lower bound on the distance (cells) from each grid point to the nearest blocked square."""
        return self.edt_cells.ravel()[self.flat_index(gx, gy)] - SQRT2


class StaticCaster:
    """Exact ray casting against the blocked squares of a ``BlockedField`` (see the module doc)."""

    def __init__(self, field: BlockedField) -> None:
        self.field = field
        self.shape = field.edt_cells.shape
        self.edt_flat = field.edt_cells.ravel()
        # safe sphere step from any point of a cell; 0 on blocked cells, where the row step is <= 0,
        # so that a beam that entered a blocked cell stays there
        self.sphere_flat = np.maximum(self.edt_flat - _SQUARE_MARGIN_CELLS, 0.0)
        self.runs_flat = free_runs(field.edt_cells).ravel()

    def cast_cells(self, origin_g: np.ndarray, dirs_g: np.ndarray, t_max_cells: float) -> np.ndarray:
        """Distance (cells) along each unit direction (B, 2) in grid coordinates to the first blocked
        square, from the grid point ``origin_g`` = (gx, gy); ``inf`` when none within ``t_max_cells``.
        Exact up to ~1e-5 cells."""
        h2, w2 = self.shape
        ox, oy = float(origin_g[0]), float(origin_g[1])
        n = dirs_g.shape[0]
        out = np.full(n, np.inf)
        if not (0.0 <= ox < w2 - 2 and 0.0 <= oy < h2 - 2):
            out[:] = 0.0  # the laser is outside the map: inside "blocked"
            return out
        if self.edt_flat[(int(oy) + 1) * w2 + int(ox) + 1] <= 0.0:
            out[:] = 0.0  # the laser is inside a blocked cell
            return out
        dx = np.array(dirs_g[:, 0], dtype=np.float64)
        dy = np.array(dirs_g[:, 1], dtype=np.float64)
        # Nearly axis-parallel beams become parallel (at most 1e-5 * t cells off): a step of
        # _CROSS_EPS_CELLS must move every coordinate that changes by more than its float spacing.
        dx[np.abs(dx) < _SNAP_DIR] = 0.0
        dy[np.abs(dy) < _SNAP_DIR] = 0.0
        # Each beam in its own (major u, minor v) axes: u is the axis it moves most along.
        along_x = np.abs(dx) >= np.abs(dy)
        du = np.where(along_x, dx, dy)
        dv = np.where(along_x, dy, dx)
        ou = np.where(along_x, ox, oy) + 1.0  # padded-array coordinates
        ov = np.where(along_x, oy, ox) + 1.0
        stride_u = np.where(along_x, 1, w2)
        stride_v = np.where(along_x, w2, 1)
        sign_u = np.where(du > 0, 1, -1)
        face_u = np.where(du > 0, 0.0, 1.0)  # near face of the blocked cell at column cu + sign * k
        side_v = np.where(dv >= 0, 1.0, 0.0)  # the minor-axis boundary the beam crosses next
        run_off = np.where(along_x, np.where(du > 0, 0, 1), np.where(du > 0, 2, 3)) * (h2 * w2)
        inv_u, inv_v = 1.0 / du, _inverse(dv)
        edt, sphere, runs = self.edt_flat, self.sphere_flat, self.runs_flat
        act = np.arange(n)
        t = np.zeros(n)
        for it in range(_SPHERE_ITERS):
            u = ou + t * du
            v = ov + t * dv
            cu = u.astype(np.intp)
            cv = v.astype(np.intp)
            cell = cu * stride_u + cv * stride_v
            if it % _COMPACT_EVERY == _COMPACT_EVERY - 1:
                blocked = edt[cell] <= 0.0
                out[act[blocked]] = t[blocked]
                keep = ~blocked & (t < t_max_cells)
                act, t, u, v, cu, cv, cell = (a[keep] for a in (act, t, u, v, cu, cv, cell))
                per_beam = (ou, ov, du, dv, inv_u, inv_v, stride_u, stride_v, sign_u, face_u, side_v, run_off)
                ou, ov, du, dv, inv_u, inv_v, stride_u, stride_v, sign_u, face_u, side_v, run_off = (
                    a[keep] for a in per_beam
                )
                if act.size == 0:
                    break
            # Two safe steps, the longer is taken: the sphere bound never reaches a blocked square;
            # the row step goes to where the beam leaves its current row (minor boundary), or to the
            # face of the first blocked cell of that row if it comes first (the beam then hits it).
            # A beam inside a blocked cell gets a step of 0: it stays where it hit.
            k = runs[run_off + cell]
            t_block = (cu + sign_u * k + face_u - u) * inv_u
            t_row = (cv + side_v - v) * inv_v
            t = t + np.maximum(sphere[cell], np.minimum(t_block, t_row) + _CROSS_EPS_CELLS)
        else:
            self._finish(act, t, ou + t * du, ov + t * dv, du, dv, stride_u == 1, t_max_cells, out)
        out[out > t_max_cells] = np.inf  # a hit found by the step that crossed t_max
        return out

    def _finish(self, act, t, u, v, du, dv, along_x, t_max_cells, out) -> None:
        """Beams the loop did not finish (long grazes of diagonal walls): exact traversal."""
        h2, w2 = self.shape
        x1, y1 = np.where(along_x, u, v), np.where(along_x, v, u)  # padded coordinates now
        dx, dy = np.where(along_x, du, dv), np.where(along_x, dv, du)
        blocked = self.edt_flat[y1.astype(np.intp) * w2 + x1.astype(np.intp)] <= 0.0
        out[act[blocked]] = t[blocked]
        t_exit = t + _grid_exit_cells(x1 - 1.0, y1 - 1.0, dx, dy, w2 - 2, h2 - 2)
        t_end = np.minimum(t_exit + 0.5, t_max_cells)
        keep = ~blocked & (t < t_end)
        ox1, oy1 = x1[keep] - t[keep] * dx[keep], y1[keep] - t[keep] * dy[keep]
        _finish_exact(self.edt_flat, w2, ox1, oy1, act[keep], t[keep], t_end[keep], dx[keep], dy[keep], out)


def _finish_exact(edt, w2, ox1, oy1, act, t, t_end, dx, dy, out) -> None:
    """Exact cell traversal of the beams still running (long grazes of diagonal walls), a chunk of
    cell boundaries at a time: the crossings of both axes are merged and the cell after each one
    is checked. ``ox1, oy1``: per-beam origins in padded-array coordinates."""
    k = np.arange(_MARCH_CHUNK, dtype=np.float64)
    while act.size:
        x0 = ox1 + t * dx
        y0 = oy1 + t * dy
        with np.errstate(divide="ignore", invalid="ignore"):
            bx = np.where((dx > 0)[:, None], np.floor(x0)[:, None] + 1.0 + k, np.floor(x0)[:, None] - k)
            by = np.where((dy > 0)[:, None], np.floor(y0)[:, None] + 1.0 + k, np.floor(y0)[:, None] - k)
            tx = np.where(np.abs(dx)[:, None] > 1e-15, t[:, None] + (bx - x0[:, None]) / dx[:, None], np.inf)
            ty = np.where(np.abs(dy)[:, None] > 1e-15, t[:, None] + (by - y0[:, None]) / dy[:, None], np.inf)
        t_chunk = np.minimum(np.minimum(tx[:, -1], ty[:, -1]), t_end)
        ts = np.sort(np.concatenate([t[:, None], tx, ty], axis=1), axis=1)
        ts = np.minimum(ts, t_chunk[:, None])
        probe = np.minimum(ts + _CROSS_EPS_CELLS, t_end[:, None])
        px = (ox1[:, None] + probe * dx[:, None]).astype(np.intp)
        py = (oy1[:, None] + probe * dy[:, None]).astype(np.intp)
        blocked = edt[py * w2 + px] <= 0.0
        any_hit = blocked.any(axis=1)
        rows = np.flatnonzero(any_hit)
        if rows.size:
            out[act[rows]] = ts[rows, np.argmax(blocked[rows], axis=1)]
        keep = ~any_hit & (t_chunk < t_end)
        act, t, t_end, dx, dy, ox1, oy1 = (a[keep] for a in (act, t_chunk, t_end, dx, dy, ox1, oy1))


