"""Helpers shared by the perception tests: hand-built grids and a ray-cast laser.

Imported by the other ``test_perception_*`` files (pytest puts ``tests/`` on sys.path).
"""

from __future__ import annotations

import math

import numpy as np

from common.geometry import Pose2D
from common.grid import GridMap
from common.scan import LaserScan


def room_grid(h: int = 40, w: int = 60, res: float = 0.1, boxes=(), name: str = "room") -> GridMap:
    """A rectangular room with a one-cell wall border; ``boxes`` = (r0, r1, c0, c1) blocks."""
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = True
    occ[:, 0] = occ[:, -1] = True
    for r0, r1, c0, c1 in boxes:
        occ[r0:r1, c0:c1] = True
    return GridMap(name, ~occ, occ, res)


def cast_scan(
    grid: GridMap,
    pose: Pose2D,
    *,
    n_beams: int = 720,
    fov_rad: float = 2 * math.pi,
    range_max_m: float = 30.0,
    discs_xy=(),
    disc_radius_m: float = 0.3,
    stamp_s: float = 0.0,
) -> LaserScan:
    """Ray-cast a scan on the grid's blocked cells plus circular people (truth)."""
    if fov_rad >= 2 * math.pi - 1e-9:
        inc = 2 * math.pi / n_beams
        a_min = -math.pi
    else:
        inc = fov_rad / (n_beams - 1)
        a_min = -fov_rad / 2
    ang = a_min + inc * np.arange(n_beams) + pose.yaw_rad
    step = grid.resolution_m / 5
    t = np.arange(step, range_max_m + step, step)
    ux, uy = np.cos(ang), np.sin(ang)
    px = pose.x_m + ux[:, None] * t[None, :]
    py = pose.y_m + uy[:, None] * t[None, :]
    rc = grid.cells_from_points(np.stack([px.ravel(), py.ravel()], axis=1))
    inside = grid.contains_cells(rc)
    blocked = np.ones(rc.shape[0], dtype=bool)
    blocked[inside] = grid.blocked[rc[inside, 0], rc[inside, 1]]
    blocked = blocked.reshape(px.shape)
    first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), -1)
    ranges = np.where(first >= 0, t[np.maximum(first, 0)], np.inf)
    for cx, cy in np.asarray(discs_xy, dtype=float).reshape(-1, 2):
        ox, oy = pose.x_m - cx, pose.y_m - cy
        b = ux * ox + uy * oy
        c = ox * ox + oy * oy - disc_radius_m**2
        disc = b * b - c
        hit = disc >= 0
        tt = np.where(hit, -b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        tt = np.where(tt > 0, tt, np.inf)
        ranges = np.minimum(ranges, tt)
    ranges = np.where(ranges > range_max_m, np.inf, ranges).astype(np.float32)
    return LaserScan(stamp_s, a_min, inc, ranges, 0.05, range_max_m)


def test_cast_scan_hits_the_walls_of_a_room():
    grid = room_grid(20, 20, 0.1)
    scan = cast_scan(grid, Pose2D(1.0, 1.0, 0.0), n_beams=8)
    # beam 4 points at +x (angle 0): the wall's inner face is at x = 1.9
    assert abs(float(scan.ranges_m[4]) - 0.9) < 0.03
    assert np.all(np.isfinite(scan.ranges_m))


def test_cast_scan_sees_a_disc():
    grid = room_grid(20, 40, 0.1)
    scan = cast_scan(grid, Pose2D(1.0, 1.0, 0.0), n_beams=8, discs_xy=[(2.0, 1.0)])
    assert abs(float(scan.ranges_m[4]) - 0.7) < 1e-4
