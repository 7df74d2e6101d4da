"""The offline planning stage (paper Sec. 6, Fig. 5(b)-(c)): D_so, partitions P (Alg. 1), graph G_P.

``build_offline_plan`` runs once per map before the mission: the FMM distance from the static
obstacles D_so (Alg. 1 line 1), the C-space (free cells where the robot disc fits,
``d_so_m >= R``) with, for every cell, its nearest C-space cell (goals on cells the robot cannot
stand on are moved there), the partitions of Alg. 1 and their adjacency graph (Sec. 6.2) whose
edge cost is c_t = d_ij / v_max (Sec. 7.1.1).

``monitor_target`` is the set of cells to monitor (free cells 4-connected to the start cell) and
``partition_of`` maps a world point to its partition (the root of the Dijkstra tree of Sec. 7.1.1).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from common.cells import nonzero_rc
from common.errors import ConfigError, MapError, StartOccupied
from common.grid import GridMap
from common.offline.distance import static_distance_m
from common.offline.graph import PartitionGraph, build_partition_graph
from common.offline.partition import Partitioning, partition_scenario
from common.robot import RobotConfig


@dataclass(frozen=True)
class OfflineConfig:
    min_clearance_m: float | None = None  # Alg. 1 stop floor for v_p, metres; None = robot radius
    fmm_order: int = 2  # order of the skfmm schemes (1 or 2), dimensionless
    clearance_margin_m: float = 0.1  # C-space keeps the robot disc this far from walls, metres

    def __post_init__(self) -> None:
        m = self.min_clearance_m
        if m is not None and not (isinstance(m, (int, float)) and math.isfinite(m) and m > 0):
            raise ConfigError(f"offline.min_clearance_m must be a positive number or None, got {m!r}")
        cm = self.clearance_margin_m
        if not (isinstance(cm, (int, float)) and math.isfinite(cm) and cm >= 0):
            raise ConfigError(f"offline.clearance_margin_m must be a non-negative number, got {cm!r}")
        if self.fmm_order not in (1, 2) or isinstance(self.fmm_order, bool):
            raise ConfigError(f"offline.fmm_order must be 1 or 2, got {self.fmm_order!r}")


@dataclass(frozen=True, eq=False)
class OfflinePlan:
    grid: GridMap
    d_so_m: np.ndarray  # float64 [H, W]: distance to the nearest blocked cell surface, metres (0 on blocked)
    cspace_free: np.ndarray  # bool [H, W]: free & d_so_m >= robot radius + margin (the robot disc fits)
    nearest_cspace_rc: np.ndarray  # int32 [H, W, 2]: (row, col) of the nearest C-space cell
    partitions: Partitioning
    graph: PartitionGraph
    timings_s: dict[str, float]  # wall time of each stage: distance, cspace, partition, graph, total
    robot: RobotConfig = field(default_factory=RobotConfig)  # the robot the plan was built for


def build_offline_plan(grid: GridMap, *, robot: RobotConfig, cfg: OfflineConfig | None = None) -> OfflinePlan:
    """Sec. 6: D_so, C-space, partitions (Alg. 1) and G_P for ``grid``.

    Raises ``MapError`` when no free cell is wide enough for the robot (or for the floor).
    """
    cfg = OfflineConfig() if cfg is None else cfg
    clearance_m = robot.radius_m + cfg.clearance_margin_m
    floor_m = clearance_m if cfg.min_clearance_m is None else float(cfg.min_clearance_m)
    t0 = time.perf_counter()
    d_so = static_distance_m(grid, order=cfg.fmm_order)
    t1 = time.perf_counter()
    # the path follower does not track the path exactly and the FMM distance is approximate:
    # C-space keeps a margin beyond the robot radius (like a costmap's inflation)
    cspace = grid.free & (d_so >= clearance_m)
    if not cspace.any():
        raise MapError(
            f"map {grid.name!r}: no free cell is {robot.radius_m} m (the robot radius) from the obstacles"
        )
    _, idx = ndimage.distance_transform_edt(~cspace, return_indices=True)
    nearest = np.stack([idx[0], idx[1]], axis=-1).astype(np.int32)
    t2 = time.perf_counter()
    parts = partition_scenario(grid, d_so, min_clearance_m=floor_m, order=cfg.fmm_order)
    if parts.n_partitions == 0:
        raise MapError(f"map {grid.name!r}: no free cell is {floor_m} m (min_clearance_m) from the obstacles")
    t3 = time.perf_counter()
    graph = build_partition_graph(parts)
    t4 = time.perf_counter()
    for a in (d_so, cspace, nearest):
        a.setflags(write=False)
    timings = {
        "distance": t1 - t0,
        "cspace": t2 - t1,
        "partition": t3 - t2,
        "graph": t4 - t3,
        "total": t4 - t0,
    }
    return OfflinePlan(grid, d_so, cspace, nearest, parts, graph, timings, robot)


def _start_cell(grid: GridMap, point_xy) -> tuple[int, int]:
    rc = grid.cells_from_points(np.asarray(point_xy, dtype=np.float64).reshape(1, 2))
    if not grid.contains_cells(rc)[0]:
        raise StartOccupied(f"point {tuple(np.ravel(point_xy))} is outside map {grid.name!r}")
    return int(rc[0, 0]), int(rc[0, 1])


def monitor_target(grid: GridMap, start_xy) -> np.ndarray:
    """Cells to monitor, bool [H, W]: free cells 4-connected to the start cell.

    Raises ``StartOccupied`` if the start is outside the map or on a blocked cell.
    """
    r, c = _start_cell(grid, start_xy)
    if not grid.free[r, c]:
        raise StartOccupied(f"start {tuple(np.ravel(start_xy))} is on a blocked cell of map {grid.name!r}")
    comp, _ = ndimage.label(grid.free)
    return comp == comp[r, c]


def partition_of(plan: OfflinePlan, point_xy) -> int:
    """Partition index of a world point; on an unlabelled cell (or off the map) the nearest labelled one.

    Returns -1 only if no cell is labelled (cannot happen for a built plan).
    """
    labels = plan.partitions.labels
    h, w = labels.shape
    rc = plan.grid.cells_from_points(np.asarray(point_xy, dtype=np.float64).reshape(1, 2))[0]
    r, c = int(rc[0]), int(rc[1])
    cr, cc = min(max(r, 0), h - 1), min(max(c, 0), w - 1)
    if r == cr and c == cc and labels[r, c] >= 0:
        return int(labels[r, c])
    n = 8
    while True:  # growing windows; a hit at window radius n is the nearest once n >= its distance
        r0, r1, c0, c1 = max(cr - n, 0), min(cr + n + 1, h), max(cc - n, 0), min(cc + n + 1, w)
        win = labels[r0:r1, c0:c1]
        rr, cc_ = nonzero_rc(win >= 0)
        full = r0 == 0 and c0 == 0 and r1 == h and c1 == w
        if rr.size:
            d2 = (rr + r0 - r) ** 2 + (cc_ + c0 - c) ** 2
            k = int(np.argmin(d2))
            if d2[k] <= n * n or full:
                return int(win[rr[k], cc_[k]])
        elif full:
            return -1
        n *= 2


def plan_to_json(plan: OfflinePlan) -> dict:
    """A JSON-ready summary of the plan (for ``mada offline``); costs use ``plan.robot.v_max_mps``."""
    p = plan.partitions
    g = plan.graph
    cost = g.edge_cost_s(plan.robot.v_max_mps)
    return {
        "map": plan.grid.name,
        "shape_rc": [int(s) for s in plan.grid.shape],
        "resolution_m": float(plan.grid.resolution_m),
        "robot_radius_m": float(plan.robot.radius_m),
        "v_max_mps": float(plan.robot.v_max_mps),
        "n_partitions": p.n_partitions,
        "n_edges": int(g.edges.shape[0]),
        "cspace_cells": int(plan.cspace_free.sum()),
        "partitions": [
            {
                "id": k,
                "point_xy_m": [float(v) for v in p.points_xy[k]],
                "point_rc": [int(v) for v in p.points_rc[k]],
                "v_p_m": float(p.v_p_m[k]),
                "cell_count": int(p.cell_counts[k]),
                "d_min_m": float(p.d_min_m[k]),
                "d_max_m": float(p.d_max_m[k]),
            }
            for k in range(p.n_partitions)
        ],
        "edges": [
            {"i": int(i), "j": int(j), "d_ij_m": float(d), "cost_s": float(c)}
            for (i, j), d, c in zip(g.edges.tolist(), g.d_ij_m.tolist(), cost.tolist(), strict=True)
        ],
        "timings_s": {k: float(v) for k, v in plan.timings_s.items()},
    }
