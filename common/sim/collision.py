"""Exact footprint tests against the static map and the people (paper Sec. 8.1.2, 8.1.4).

The static world is the set of blocked *cell squares* of the grid (occupied or
unknown, ``GridMap.blocked``); everything outside the grid is blocked too. The
robot is a disc of radius R and every person a rectangle (length along its
heading, width across), given as rows ``(x, y, yaw, length, width)``.

- disc vs map: the distance from the disc centre to the nearest blocked square is
  below R (the squares in the disc's bounding box are tested exactly); people move
  with this test on the disc around their rectangle (``people.py``);
- rectangle vs map (the paper's "the randomly generated manoeuvre is checked for
  potential collisions in the subsequent time step"): separating-axis test of the
  oriented rectangle against every blocked square of its bounding box;
- disc vs rectangle: the distance from the centre to the rectangle below R.

``BlockedField`` holds a Euclidean distance transform of the free cells (in
cells, padded by one blocked ring for the outside) that makes all of these
cheap: a footprint far from every wall is accepted without looking at cells, and
the laser (``laser.py``) sphere-traces on the same field.
"""

from __future__ import annotations

import math

import numpy as np

from common.raycast import BlockedField

SQRT2 = math.sqrt(2.0)
_EPS = 1e-9  # touching (distance exactly 0 / exactly R) is not an overlap


def discs_hit_blocked(field: BlockedField, centres_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """bool [N]: which discs of radius ``radius_m`` overlap a blocked cell square (or leave the grid)."""
    centres = np.asarray(centres_xy, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(centres.shape[0], dtype=bool)
    if centres.shape[0] == 0:
        return out
    gx, gy = field.to_grid(centres)
    rc = radius_m / field.resolution_m
    idx = np.flatnonzero(field.clearance_lower_bound_cells(gx, gy) < rc)
    if idx.size == 0:
        return out
    gx, gy = gx[idx], gy[idx]
    k = math.floor(2.0 * rc) + 2
    offs = np.arange(k)
    cols = np.floor(gx - rc).astype(np.intp)[:, None, None] + offs[None, None, :]
    rows = np.floor(gy - rc).astype(np.intp)[:, None, None] + offs[None, :, None]
    blocked = field.cell_values(rows, cols) <= 0.0  # [n, k, k]
    dx = np.maximum(np.abs(cols + 0.5 - gx[:, None, None]) - 0.5, 0.0)
    dy = np.maximum(np.abs(rows + 0.5 - gy[:, None, None]) - 0.5, 0.0)
    out[idx] = np.any(blocked & (dx * dx + dy * dy < rc * rc - _EPS), axis=(1, 2))
    return out


def disc_hits_blocked(field: BlockedField, centre_xy: np.ndarray, radius_m: float) -> bool:
    """True when the disc overlaps a blocked cell square (or leaves the grid)."""
    return bool(discs_hit_blocked(field, centre_xy, radius_m)[0])


def rects_hit_blocked(field: BlockedField, rects: np.ndarray) -> np.ndarray:
    """bool [N]: which rectangles ``(x, y, yaw, length, width)`` overlap a blocked square."""
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    n = rects.shape[0]
    out = np.zeros(n, dtype=bool)
    if n == 0:
        return out
    res = field.resolution_m
    gx, gy = field.to_grid(rects[:, :2])
    hl = 0.5 * rects[:, 3] / res
    hw = 0.5 * rects[:, 4] / res
    near = field.clearance_lower_bound_cells(gx, gy) < np.hypot(hl, hw) + _EPS
    idx = np.flatnonzero(near)
    if idx.size == 0:
        return out
    gx, gy, hl, hw = gx[idx], gy[idx], hl[idx], hw[idx]
    psi = field.yaw_in_grid_rad(rects[idx, 2])
    c, s = np.cos(psi), np.sin(psi)
    ex = np.abs(hl * c) + np.abs(hw * s)  # half extents of the bounding box
    ey = np.abs(hl * s) + np.abs(hw * c)
    k = math.ceil(2.0 * float(max(ex.max(), ey.max()))) + 2
    offs = np.arange(k)
    cols = np.floor(gx - ex).astype(np.intp)[:, None, None] + offs[None, None, :]
    rows = np.floor(gy - ey).astype(np.intp)[:, None, None] + offs[None, :, None]
    blocked = field.cell_values(rows, cols) <= 0.0  # [n, k, k]
    qx = cols + 0.5 - gx[:, None, None]  # square centre relative to the rectangle centre
    qy = rows + 0.5 - gy[:, None, None]
    c3, s3 = c[:, None, None], s[:, None, None]
    half_sq = (0.5 * (np.abs(c) + np.abs(s)))[:, None, None]  # a unit square's half extent on u / v
    overlap = (
        (np.abs(qx) < ex[:, None, None] + 0.5 - _EPS)
        & (np.abs(qy) < ey[:, None, None] + 0.5 - _EPS)
        & (np.abs(qx * c3 + qy * s3) < hl[:, None, None] + half_sq - _EPS)
        & (np.abs(-qx * s3 + qy * c3) < hw[:, None, None] + half_sq - _EPS)
    )
    out[idx] = np.any(blocked & overlap, axis=(1, 2))
    return out


def point_rect_distance_m(point_xy: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """float [N]: distance from a point to each rectangle ``(x, y, yaw, length, width)`` (0 inside)."""
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    p = np.asarray(point_xy, dtype=np.float64).reshape(2)
    dx = p[0] - rects[:, 0]
    dy = p[1] - rects[:, 1]
    c, s = np.cos(rects[:, 2]), np.sin(rects[:, 2])
    u = np.abs(c * dx + s * dy) - 0.5 * rects[:, 3]
    v = np.abs(-s * dx + c * dy) - 0.5 * rects[:, 4]
    return np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0))


def disc_rect_clearance_m(centre_xy: np.ndarray, radius_m: float, rects: np.ndarray) -> np.ndarray:
    """float [N]: gap between a disc and each rectangle, 0 when they touch or overlap."""
    return np.maximum(point_rect_distance_m(centre_xy, rects) - radius_m, 0.0)
