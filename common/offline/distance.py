"""Distance from the static obstacles, D_so (paper Sec. 6.1, Alg. 1 line 1; Sec. 5.2 eq. (1)).

``static_distance_m(grid)`` is the map's distance field "nabla D_so" of Alg. 1, computed with the
Fast Marching Method (``skfmm.distance``) as the paper does.

What the number means
---------------------
Blocked cells (occupied or unknown) are solid squares. ``phi = +1`` on free cells and ``-1`` on
blocked ones puts skfmm's zero level set half-way between a free and a blocked cell centre, i.e. on
the shared cell edge, which is the obstacle surface. So for a free cell,

    d_so_m[r, c] = distance from the cell centre to the surface of the nearest blocked cell,

(a free cell touching a wall gets ``0.5 * resolution``; where two fronts meet - the medial axis,
e.g. a room's diagonals - first-order FMM updates read up to ~0.3 cell low, which errs on the safe
side). No half-cell correction is applied: this is already the quantity the planner needs,
``d_so_m >= R`` <=> a disc of radius R centred on the cell centre touches no blocked cell. Blocked
cells get 0. The space outside the grid counts as blocked (the grid is padded with one blocked
cell), so a free cell on the map border is ``0.5 * resolution`` from "the wall" and a map without
any blocked cell still has a finite distance field.
"""

from __future__ import annotations

import numpy as np
import skfmm

from common.grid import GridMap


def static_distance_m(grid: GridMap, *, order: int = 2) -> np.ndarray:
    """D_so: distance (m) from each free cell centre to the nearest blocked cell surface; 0 on blocked.

    Returns float64 [H, W]. ``order`` is the FMM order (1 or 2) passed to ``skfmm.distance``.
    """
    free = grid.free
    out = np.zeros(grid.shape, dtype=np.float64)
    if not free.any():
        return out
    phi = -np.ones((free.shape[0] + 2, free.shape[1] + 2), dtype=np.float64)
    phi[1:-1, 1:-1][free] = 1.0
    d = np.asarray(skfmm.distance(phi, dx=float(grid.resolution_m), order=order), dtype=np.float64)
    inner = d[1:-1, 1:-1]
    # FMM gives exactly 0.5 cell next to a wall; the clamp only guards against round-off.
    out[free] = np.maximum(inner[free], 0.5 * grid.resolution_m)
    return out
