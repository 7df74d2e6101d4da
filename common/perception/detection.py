"""Visible dynamic obstacles from one laser scan: Alg. 3 line 1 (Sec. 7.2.1).

x_vo = {x in x_v | M(x) = 0, x not in x_so}: the laser returns that the static map
does not explain. A return is *static* when it falls on a blocked cell or within
``static_tolerance_m`` (plus half a cell diagonal, for the cell discretisation) of one,
read from the offline distance map d_so (metres from each cell to the nearest blocked
cell, 0 on blocked cells, ``common.offline.distance.static_distance_m``). The rest are
*dynamic* returns.

Clustering (beam order, vectorised): consecutive dynamic returns (in beam order) join
the same cluster when they are at most ``cluster_gap_m`` apart; for a 360 deg scan the
last and the first cluster join across the wrap-around under the same rule. Clusters
with fewer than ``min_points`` returns are dropped as noise (their points keep label -1).

Obstacle estimate per cluster. A laser only sees the near face of a person, so the mean
of the returns lies in front of the body. With u the unit view direction from the laser
to the returns' mean, the radius is half the returns' extent across u, clipped to
[default_radius_m, max_radius_m], and the centroid is placed on the ray from the laser
through the returns' mean, at the depth of the nearest return along that ray plus the
radius: for a disc of radius R this is exactly its centre; for a flat face it puts the
centre R behind the face.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.errors import ConfigError
from common.geometry import Pose2D
from common.grid import GridMap
from common.scan import LaserScan

__all__ = ["DetectionConfig", "Detections", "detect_obstacles", "dynamic_return_mask"]


@dataclass(frozen=True)
class DetectionConfig:
    static_tolerance_m: float = 0.15  # a return within this of a blocked cell is the wall
    cluster_gap_m: float = 0.35  # max distance between consecutive returns of one obstacle
    min_points: int = 2  # returns needed for a cluster to be an obstacle
    default_radius_m: float = 0.3  # smallest obstacle radius reported (a person's footprint)
    max_radius_m: float = 1.0  # largest obstacle radius reported

    def __post_init__(self) -> None:
        for name in ("static_tolerance_m", "cluster_gap_m", "default_radius_m", "max_radius_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"detection.{name} must be a non-negative number, got {v!r}")
        if self.cluster_gap_m <= 0 or self.default_radius_m <= 0:
            raise ConfigError("detection.cluster_gap_m and detection.default_radius_m must be positive")
        if self.max_radius_m < self.default_radius_m:
            raise ConfigError(
                f"detection.max_radius_m ({self.max_radius_m}) must be >= default_radius_m "
                f"({self.default_radius_m})"
            )
        if not (isinstance(self.min_points, int) and self.min_points >= 1):
            raise ConfigError(f"detection.min_points must be an integer >= 1, got {self.min_points!r}")


@dataclass(frozen=True, eq=False)
class Detections:
    """The obstacles seen in one scan (x_vo, clustered)."""

    centroids_xy: np.ndarray  # float [K, 2] estimated obstacle centres, world metres
    radii_m: np.ndarray  # float [K] estimated footprint radii
    points_xy: np.ndarray  # float [M, 2] every dynamic return, in beam order
    labels: np.ndarray  # int [M] cluster index of each return in [0, K), -1 = dropped as noise
    stamp_s: float = 0.0  # the scan's time

    @property
    def count(self) -> int:
        return int(self.centroids_xy.shape[0])

    def __len__(self) -> int:
        return self.count

    @classmethod
    def empty(cls, stamp_s: float = 0.0) -> Detections:
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, dtype=np.int64), stamp_s)


def dynamic_return_mask(
    points_xy: np.ndarray, *, grid: GridMap, d_so_m: np.ndarray, static_tolerance_m: float
) -> np.ndarray:
    """Bool [N]: returns that the static map does not explain (free cell, away from walls)."""
    rc = grid.cells_from_points(points_xy)
    inside = grid.contains_cells(rc)
    out = np.zeros(rc.shape[0], dtype=bool)
    if not inside.any():
        return out
    tol = static_tolerance_m + 0.5 * math.sqrt(2.0) * grid.resolution_m
    r, c = rc[inside, 0], rc[inside, 1]
    out[inside] = grid.free[r, c] & (d_so_m[r, c] > tol)
    return out


def detect_obstacles(
    scan: LaserScan,
    pose: Pose2D,
    *,
    grid: GridMap,
    d_so_m: np.ndarray,
    cfg: DetectionConfig | None = None,
) -> Detections:
    """Alg. 3 line 1: cluster the returns on free space into obstacles (see module doc)."""
    cfg = cfg or DetectionConfig()
    d_so_m = np.asarray(d_so_m)
    if d_so_m.shape != grid.shape:
        raise ValueError(f"d_so_m shape {d_so_m.shape} differs from the grid {grid.shape}")
    stamp = float(scan.stamp_s)
    pts = scan.hit_points_xy(pose)
    if pts.shape[0] == 0:
        return Detections.empty(stamp)
    dyn = dynamic_return_mask(pts, grid=grid, d_so_m=d_so_m, static_tolerance_m=cfg.static_tolerance_m)
    p = pts[dyn]
    m = p.shape[0]
    if m == 0:
        return Detections.empty(stamp)

    # Break between consecutive dynamic returns farther apart than the gap.
    step = np.hypot(*(np.diff(p, axis=0).T)) if m > 1 else np.zeros(0)
    brk = np.concatenate([[0], (step > cfg.cluster_gap_m).astype(np.int64)])
    lab = np.cumsum(brk)
    n_cl = int(lab[-1]) + 1
    if scan.covers_full_circle() and n_cl > 1 and math.dist(p[-1], p[0]) <= cfg.cluster_gap_m:
        lab[lab == n_cl - 1] = 0  # the last cluster continues the first across the wrap
        n_cl -= 1
    sizes = np.bincount(lab, minlength=n_cl)
    keep = sizes >= cfg.min_points
    new_id = np.full(n_cl, -1, dtype=np.int64)
    new_id[keep] = np.arange(int(keep.sum()))
    labels = new_id[lab]
    k = int(keep.sum())
    if k == 0:
        return Detections(np.zeros((0, 2)), np.zeros(0), p, labels, stamp)

    sel = labels >= 0
    ls, ps = labels[sel], p[sel]
    cnt = np.bincount(ls, minlength=k).astype(np.float64)
    mean = np.stack([np.bincount(ls, ps[:, 0], k), np.bincount(ls, ps[:, 1], k)], axis=1) / cnt[:, None]
    laser = scan.laser_pose(pose).xy
    view = mean - laser
    view_len = np.hypot(view[:, 0], view[:, 1])
    u = view / np.maximum(view_len, 1e-9)[:, None]
    rel = ps - laser
    depth = np.einsum("ij,ij->i", rel, u[ls])
    lateral = rel[:, 1] * u[ls, 0] - rel[:, 0] * u[ls, 1]
    near = np.full(k, np.inf)
    np.minimum.at(near, ls, depth)
    lat_lo = np.full(k, np.inf)
    lat_hi = np.full(k, -np.inf)
    np.minimum.at(lat_lo, ls, lateral)
    np.maximum.at(lat_hi, ls, lateral)
    rad = np.clip(0.5 * (lat_hi - lat_lo), cfg.default_radius_m, cfg.max_radius_m)
    centroids = laser + u * (near + rad)[:, None]
    return Detections(centroids, rad, p, labels, stamp)
