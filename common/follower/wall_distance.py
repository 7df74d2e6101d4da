"""D_so (the distance to the static obstacles, Sec. 6) at arbitrary world points, bilinear between cell
centres. Shared by the DWA follower and the people-aware safety layer (`people_safety`)."""

from __future__ import annotations

import numpy as np

from common.grid import GridMap


def wall_distance_m(grid: GridMap, d_so_m: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
    """D_so (N,) at world points, bilinear between cell centres; outside the map = -1 (a wall).

    The cell-centre value alone is off by up to half a cell diagonal (3.5 cm at 0.05 m) for a
    point elsewhere in the cell: enough to cut a corner into a wall, or, with that much margin,
    to find no admissible arc in a door the FMM path goes through.
    """
    g = grid.grid_from_world(points_xy) - 0.5  # (col, row) relative to cell centres
    c0 = np.floor(g[:, 0]).astype(np.int64)
    r0 = np.floor(g[:, 1]).astype(np.int64)
    fc = g[:, 0] - c0
    fr = g[:, 1] - r0
    h, w = grid.shape
    out = np.zeros(g.shape[0])
    for dr, dc, wt in ((0, 0, (1 - fr) * (1 - fc)), (0, 1, (1 - fr) * fc),
                       (1, 0, fr * (1 - fc)), (1, 1, fr * fc)):
        r, c = r0 + dr, c0 + dc
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        val = np.full(g.shape[0], -1.0)
        val[inside] = d_so_m[r[inside], c[inside]]
        out += wt * val
    return out
