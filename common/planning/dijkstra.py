"""Dijkstra on an inflated costmap: the global planner of the "dd" comparator (Dijkstra + DWA,
paper Sec. 8.3.2, Fig. 26; move_base's global planner).

The costmap: lethal = outside the C-space (``plan.cspace_free``: the robot disc would touch a wall)
or inside a visible obstacle inflated by its radius + safety_factor x R (as eq. (6)); a thin
inflation band of ``INFLATION_M`` next to the C-space border at a lower speed; free otherwise, every
free cell with the same cost. No dynamic areas and no wall clearance beyond the band: shortest paths
that hug corners ("aggressive behaviour with high speeds ... overlooked dynamic areas").

The planner stage always extracts the path by FMM descent on the strategy's F, so ``DdStrategy``
returns the costmap as a speed map (1 on free cells, 0 on lethal ones). FMM on a uniform speed gives
the geodesic shortest path, which equals Dijkstra's on the 8-connected graph up to discretisation
(Dijkstra's 8-connected metric overestimates Euclidean lengths by at most 8 %, FMM is closer to the
true geodesic). `dijkstra_distance_m` is the 8-connected Dijkstra itself (scipy.sparse.csgraph), kept
as the reference. Goals come from MADA's high-level planner (Sec. 7.1).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from common.planning.strategies import STRATEGIES, MadaStrategy
from common.planning.velocity_map import StaticSpeeds, velocity_map

if TYPE_CHECKING:
    from common.planning.strategies import WorldView

__all__ = ["DdStrategy", "costmap_speed", "dijkstra_distance_m", "static_costmap_speed"]


INFLATION_M = 0.1  # costmap inflation beyond the robot radius (move_base's inflation layer), metres
NEAR_WALL_SPEED = 0.3  # speed (1 / cost) of the inflated band next to the C-space border, dimensionless


def static_costmap_speed(plan) -> np.ndarray:
    """The static part of `costmap_speed`: 1 / ``NEAR_WALL_SPEED`` / 0 (computed once per strategy)."""
    cspace = np.asarray(plan.cspace_free, dtype=bool)
    d_border_m = ndimage.distance_transform_edt(cspace) * float(plan.grid.resolution_m)  # to the C-space edge
    return np.where(cspace, np.where(d_border_m <= INFLATION_M, NEAR_WALL_SPEED, 1.0), 0.0)


def costmap_speed(
    plan, *, obstacles_xy, obstacle_radii_m, cfg, static: np.ndarray | None = None,
    speeds: StaticSpeeds | None = None,
) -> np.ndarray:
    """float64 [H, W]: 1 on free costmap cells, 0 on lethal ones (C-space walls, inflated obstacles),
    ``NEAR_WALL_SPEED`` within ``INFLATION_M`` of the C-space border (a thin inflation band, as
    move_base's, so that a DWA can follow the path; narrow doors stay passable)."""
    F = velocity_map(plan, areas=(), obstacles_xy=obstacles_xy, obstacle_radii_m=obstacle_radii_m, cfg=cfg,
                     speeds=speeds)
    base = static_costmap_speed(plan) if static is None else static
    return np.where(F > 0, base, 0.0)


def dijkstra_distance_m(free: np.ndarray, source_rc, *, resolution_m: float) -> np.ndarray:
    """8-connected Dijkstra distance [H, W] (metres, inf = unreachable) from ``source_rc`` over ``free``.

    Diagonal moves need both orthogonal neighbours free (no corner cutting).
    """
    free = np.asarray(free, dtype=bool)
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):  # 4 directions; the graph is undirected
        ra = np.arange(0, h - dr)[:, None]
        ca = np.arange(max(0, -dc), w - max(0, dc))[None, :]
        ok = free[ra, ca] & free[ra + dr, ca + dc]
        if dr and dc:  # both orthogonal neighbours of the diagonal step must be free (no corner cutting)
            ok &= free[ra + dr, ca] & free[ra, ca + dc]
        rows.append(idx[ra, ca][ok])
        cols.append(idx[ra + dr, ca + dc][ok])
        wts.append(np.full(int(ok.sum()), resolution_m * (math.sqrt(2.0) if dr and dc else 1.0)))
    from scipy import sparse  # here, not at the top: the processes that only read configs skip it
    from scipy.sparse import csgraph

    g = sparse.coo_matrix(
        (np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)
    ).tocsr()
    src = int(source_rc[0]) * w + int(source_rc[1])
    d = csgraph.dijkstra(g, directed=False, indices=src)
    return d.reshape(h, w)


@STRATEGIES.register("dd")  # Sec. 8.3.2 Dijkstra + DWA
class DdStrategy(MadaStrategy):
    """dd: the high-level planner's goals, shortest paths on the binary inflated costmap (no areas)."""

    name = "dd"

    def __init__(self, plan, *, robot, cfg) -> None:
        super().__init__(plan, robot=robot, cfg=cfg)
        self._static = static_costmap_speed(plan)

    def velocity_map(self, view: WorldView) -> np.ndarray:
        return costmap_speed(
            self._plan, obstacles_xy=view.obstacles_xy, obstacle_radii_m=view.obstacle_radii_m,
            cfg=self._vm_cfg, static=self._static, speeds=self._speeds,
        )
