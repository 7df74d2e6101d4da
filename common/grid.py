"""The static map as a grid, and the transforms between cells and world points.

Conventions (used everywhere in mada):
- arrays are indexed ``[row, col]``; row 0 is the *lowest* y (the ROS map_server
  image is flipped on load so that the YAML origin is the centre-left corner of
  cell (0, 0));
- ``cell_rc`` is an integer (row, col) pair, ``point_xy`` a world point in metres;
- the world (map) frame is the one of the YAML ``origin`` [x, y, yaw]; a non-zero
  yaw rotates the grid about its origin, as map_server defines it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.errors import MapError

# Bounds of a map the stack accepts from a file or the network (issue 18). The `large` map at
# 0.025 m is 3.1 M cells (156 ms planning cycles at p95); a map of MAX_MAP_CELLS takes ~0.7 GB to
# load and is already far beyond what the planner plans on in real time.
MAX_MAP_CELLS = 16_000_000
MIN_RESOLUTION_M = 1e-3  # cell side, metres
MAX_RESOLUTION_M = 10.0
MAX_EXTENT_M = 1e5  # |origin| and the map's side, metres (100 km: a building, not a continent)


@dataclass(frozen=True, eq=False)
class GridMap:
    """A static occupancy map: free / occupied / unknown cells.

    Unknown cells are neither traversable nor to be monitored.
    """

    name: str
    free: np.ndarray  # bool [H, W]: cells the robot may occupy and must monitor
    occupied: np.ndarray  # bool [H, W]: static obstacles
    resolution_m: float  # cell side length, metres
    origin_xy_m: tuple[float, float] = (0.0, 0.0)  # world position of cell (0,0)'s outer corner
    origin_yaw_rad: float = 0.0  # rotation of the grid in the world frame
    _cos_sin: tuple[float, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        free = np.asarray(self.free, dtype=bool)
        occ = np.asarray(self.occupied, dtype=bool)
        if free.ndim != 2 or free.shape != occ.shape:
            raise MapError(f"map {self.name!r}: free and occupied masks must be 2-D and equal in shape")
        if min(free.shape) < 2:
            raise MapError(f"map {self.name!r}: grid {free.shape} is too small")
        if np.any(free & occ):
            raise MapError(f"map {self.name!r}: a cell cannot be both free and occupied")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise MapError(
                f"map {self.name!r}: resolution must be a positive number, got {self.resolution_m}"
            )
        ox, oy = (float(v) for v in self.origin_xy_m)
        if not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(self.origin_yaw_rad)):
            raise MapError(f"map {self.name!r}: origin must be finite")
        free.setflags(write=False)
        occ.setflags(write=False)
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "origin_xy_m", (ox, oy))
        object.__setattr__(self, "_cos_sin", (math.cos(self.origin_yaw_rad), math.sin(self.origin_yaw_rad)))

    # -- shape -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    @property
    def unknown(self) -> np.ndarray:
        return ~(self.free | self.occupied)

    @property
    def blocked(self) -> np.ndarray:
        """Cells that stop motion and rays: occupied or unknown."""
        return ~self.free

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in metres."""
        h, w = self.shape
        return (w * self.resolution_m, h * self.resolution_m)

    @property
    def cell_area_m2(self) -> float:
        return self.resolution_m**2

    # -- transforms ----------------------------------------------------------
    def grid_from_world(self, points_xy: np.ndarray) -> np.ndarray:
        """World points (N, 2) -> continuous grid coordinates (N, 2) as (col, row) in cells.

        Cell (r, c) spans [c, c+1) x [r, r+1) in these coordinates.
        """
        p = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        c, s = self._cos_sin
        dx = p[:, 0] - self.origin_xy_m[0]
        dy = p[:, 1] - self.origin_xy_m[1]
        gx = (c * dx + s * dy) / self.resolution_m
        gy = (-s * dx + c * dy) / self.resolution_m
        return np.stack([gx, gy], axis=1)

    def world_from_grid(self, grid_xy: np.ndarray) -> np.ndarray:
        """Continuous grid coordinates (col, row) in cells -> world points (N, 2)."""
        g = np.asarray(grid_xy, dtype=np.float64).reshape(-1, 2) * self.resolution_m
        c, s = self._cos_sin
        x = c * g[:, 0] - s * g[:, 1] + self.origin_xy_m[0]
        y = s * g[:, 0] + c * g[:, 1] + self.origin_xy_m[1]
        return np.stack([x, y], axis=1)

    def cells_from_points(self, points_xy: np.ndarray) -> np.ndarray:
        """World points (N, 2) -> integer cells (N, 2) as (row, col); may lie outside the grid."""
        g = np.floor(self.grid_from_world(points_xy)).astype(np.int64)
        return g[:, ::-1].copy()

    def points_from_cells(self, cells_rc: np.ndarray) -> np.ndarray:
        """Integer cells (N, 2) as (row, col) -> world points of the cell centres (N, 2)."""
        rc = np.asarray(cells_rc, dtype=np.float64).reshape(-1, 2)
        return self.world_from_grid(rc[:, ::-1] + 0.5)

    def contains_cells(self, cells_rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(cells_rc).reshape(-1, 2)
        h, w = self.shape
        return (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)

    def cell_centres_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y of every cell centre, each [H, W]."""
        h, w = self.shape
        cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        xy = self.world_from_grid(np.stack([cols.ravel(), rows.ravel()], axis=1))
        return xy[:, 0].reshape(h, w), xy[:, 1].reshape(h, w)

    def is_free_point(self, point_xy: np.ndarray) -> bool:
        rc = self.cells_from_points(np.asarray(point_xy).reshape(1, 2))
        return bool(self.contains_cells(rc)[0] and self.free[rc[0, 0], rc[0, 1]])
