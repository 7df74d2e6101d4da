"""Helpers shared by the offline tests: hand-built grids (pytest puts ``tests/`` on sys.path)."""

from __future__ import annotations

import numpy as np

from common.grid import GridMap


def grid_from_occ(occ: np.ndarray, res: float = 0.1, name: str = "test") -> GridMap:
    occ = np.asarray(occ, dtype=bool)
    return GridMap(name, ~occ, occ, res)


def square_room(n: int = 40, res: float = 0.1) -> GridMap:
    """An n x n grid whose one-cell border is wall: an (n-2)-cell square room."""
    occ = np.zeros((n, n), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return grid_from_occ(occ, res, "square")


DOOR_ROWS = (14, 17)  # door rows [14, 17): 3 cells = 0.3 m, narrower than 2 * robot radius
WALL_COL = 30


def two_rooms(res: float = 0.1) -> GridMap:
    """Two 3 m x 2.9 m rooms side by side, split by wall column 30 with a 0.3 m door."""
    occ = np.zeros((32, 61), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, WALL_COL] = True
    occ[DOOR_ROWS[0] : DOOR_ROWS[1], WALL_COL] = False
    return grid_from_occ(occ, res, "two_rooms")


def rectangles_map(h: int, w: int, rects, res: float = 0.1) -> GridMap:
    """Blocked background with free rectangles (r0, r1, c0, c1) carved in."""
    occ = np.ones((h, w), dtype=bool)
    for r0, r1, c0, c1 in rects:
        occ[r0:r1, c0:c1] = False
    return grid_from_occ(occ, res, "rects")
