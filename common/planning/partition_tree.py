"""The partition graph G_P as the high-level planner walks it (paper Sec. 7.1.1-7.1.3).

`PartitionTree.tree` is T_G: Dijkstra from the robot's partition over the edges of G_P that the
robot's reachable region crosses now (an edge (i, j) is kept when some 4-adjacent pair of border
cells of i and j lies in that region, so a partition whose only way in crosses a dense dynamic area
drops out, Sec. 8.1.3); edge cost d_ij / v_max. `PartitionTree.select` is eq. (2)-(4) and Sec.
7.1.3: the cheapest branch and its first partition with reachable unseen cells. `PartitionTree.tour`
orders the partitions left as a short open tour from the robot (`common.planning.tour`; the
high-level planner's default, docs/paper-notes.md Sec. 7.1.2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from common.cells import nonzero_rc
from common.planning.goal_geometry import sum_to_root
from common.planning.tour import open_tour

if TYPE_CHECKING:
    from scipy import sparse

    from common.offline.plan import OfflinePlan


def monitoring_cost(
    *,
    visibility_range_m: float,
    v_max_mps: float,
    unseen_cells: np.ndarray,
    total_cells: np.ndarray,
    d_min_m: np.ndarray,
    d_max_m: np.ndarray,
) -> np.ndarray:
    """Eq. (4), repaired, per partition (vectorised); 0 where nothing is unseen.

    c_m = 1 if r_v >= d_max, else max(1, (r_v / v_max) |x_ns|/|x_t| (d_min d_max / r_v^2 - 1)).
    The printed formula is in metres (r_v times a ratio) while eq. (3) is in seconds: we divide by
    v_max so the sum of eq. (2) is in seconds, and clamp at 1 (the cost of a partition seen from x_p),
    because d_min d_max < r_v^2 makes the printed value negative.
    """
    r_v = float(visibility_range_m)
    unseen = np.asarray(unseen_cells, dtype=np.float64)
    frac = unseen / np.maximum(np.asarray(total_cells, dtype=np.float64), 1.0)
    d_min = np.asarray(d_min_m, dtype=np.float64)
    d_max = np.asarray(d_max_m, dtype=np.float64)
    traverse = (r_v / float(v_max_mps)) * frac * (d_min / r_v * d_max / r_v - 1.0)
    cost = np.where(r_v >= d_max, 1.0, np.maximum(1.0, traverse))
    return np.where(unseen > 0, cost, 0.0)


@dataclass(frozen=True, eq=False)
class Tree:
    """T_G of one planning call."""

    root: int  # the robot's partition
    parent: np.ndarray  # int64 [P]: parent in T_G, -1 for the root and partitions off the tree
    in_tree: np.ndarray  # bool [P]: reached by T_G
    graph: sparse.csr_matrix  # G_P restricted to the edges the robot's region crosses, cost in seconds

    def branch_to(self, end: int) -> tuple[int, ...]:
        """Partition ids of the tree path root .. ``end`` ((root, end) when ``end`` is off the tree)."""
        if not self.in_tree[end]:
            return (self.root, end)
        path = [end]
        while self.parent[path[-1]] >= 0:
            path.append(int(self.parent[path[-1]]))
        return tuple(reversed(path))


class PartitionTree:
    """Static partition data and the per-call tree, branch costs and tour (no mutable state)."""

    def __init__(self, plan: OfflinePlan, *, visibility_range_m: float, v_max_mps: float) -> None:
        grid = plan.grid
        h, w = tuple(grid.shape)
        parts = plan.partitions
        self._r_v = float(visibility_range_m)
        self._v_max = float(v_max_mps)
        self._labels = np.asarray(parts.labels, dtype=np.int64)
        labels_flat = self._labels.ravel()
        self._n = int(np.asarray(parts.points_rc).reshape(-1, 2).shape[0])
        self._points_xy = np.asarray(parts.points_xy, dtype=np.float64).reshape(-1, 2)
        self._cell_counts = np.asarray(parts.cell_counts, dtype=np.int64)
        self._d_min = np.asarray(parts.d_min_m, dtype=np.float64)
        self._d_max = np.asarray(parts.d_max_m, dtype=np.float64)
        n = max(self._n, 1)
        edges = np.asarray(plan.graph.edges, dtype=np.int64).reshape(-1, 2)
        self._edges = edges
        self._edge_codes = np.minimum(edges[:, 0], edges[:, 1]) * n + np.maximum(edges[:, 0], edges[:, 1])
        self._edge_cost_s = np.maximum(np.asarray(plan.graph.d_ij_m, dtype=np.float64) / self._v_max, 1e-12)
        # 4-adjacent cell pairs on partition borders (static): the edge (i, j) they realise
        fa = np.arange(h * w, dtype=np.int64).reshape(h, w)
        pa = np.concatenate([fa[:, :-1].ravel(), fa[:-1, :].ravel()])
        pb = np.concatenate([fa[:, 1:].ravel(), fa[1:, :].ravel()])
        la, lb = labels_flat[pa], labels_flat[pb]
        keep = (la != lb) & (la >= 0) & (lb >= 0)
        self._border_a, self._border_b = pa[keep], pb[keep]
        self._border_code = np.minimum(la[keep], lb[keep]) * n + np.maximum(la[keep], lb[keep])

    def root(self, src: tuple[int, int]) -> int:
        """The robot's partition: that of its cell, else of the nearest partition cell."""
        lab = int(self._labels[src])
        if lab >= 0:
            return lab
        rr, cc = nonzero_rc(self._labels >= 0)
        i = int(np.argmin((rr - src[0]) ** 2 + (cc - src[1]) ** 2))
        return int(self._labels[rr[i], cc[i]])

    def tree(self, root: int, comp_ok: np.ndarray) -> Tree:
        """T_G: Dijkstra over the edges of G_P that the robot's component ``comp_ok`` crosses."""
        from scipy import sparse  # here, not at the top: the processes that only read configs skip it
        from scipy.sparse.csgraph import dijkstra

        n = self._n
        crossed = comp_ok[self._border_a] & comp_ok[self._border_b]
        codes = np.unique(self._border_code[crossed])
        ok = np.isin(self._edge_codes, codes)
        i, j, cst = self._edges[ok, 0], self._edges[ok, 1], self._edge_cost_s[ok]
        m = sparse.coo_matrix(
            (np.concatenate([cst, cst]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)
        ).tocsr()
        dist, pred = dijkstra(m, directed=True, indices=root, return_predecessors=True)
        parent = np.where(pred >= 0, pred, -1).astype(np.int64)
        return Tree(root=root, parent=parent, in_tree=np.isfinite(dist), graph=m)

    def select(self, tree: Tree, rem_count: np.ndarray, reach_count: np.ndarray):
        """Eq. (2)-(4), Sec. 7.1.3: (branch b*, branch costs [P] (inf: none), p*)."""
        root, parent, in_tree = tree.root, tree.parent, tree.in_tree
        cm = monitoring_cost(
            visibility_range_m=self._r_v,
            v_max_mps=self._v_max,
            unseen_cells=rem_count,
            total_cells=self._cell_counts,
            d_min_m=self._d_min,
            d_max_m=self._d_max,
        )
        has_par = parent >= 0
        step = np.zeros(self._n)
        step[has_par] = (
            np.hypot(*(self._points_xy[has_par] - self._points_xy[parent[has_par]]).T) / self._v_max
        )
        ct_b, cm_b = sum_to_root(parent, step), sum_to_root(parent, cm)
        costs = np.where(in_tree & (reach_count > 0), ct_b + cm_b, np.inf)
        direct = (~in_tree) & (reach_count > 0)  # reachable by FMM but not via G_P (should not happen)
        if direct.any():
            d = np.hypot(*(self._points_xy[direct] - self._points_xy[root]).T) / self._v_max
            costs[direct] = d + cm[direct] + cm[root]
        branch = tree.branch_to(int(np.argmin(costs)))
        p_star = next(p for p in branch if reach_count[p] > 0)
        return branch, costs, p_star

    def tour(
        self, tree: Tree, robot_xy: np.ndarray, reach_count: np.ndarray, *, warm: tuple[int, ...] = ()
    ) -> np.ndarray:
        """The partitions with reachable cells in tour order from the robot: travel times along G_P
        between partition points, entered from the robot at its partition or a neighbour of it;
        ``warm`` (a previous tour's partition order) is the start. The root comes first when it has
        cells left."""
        from scipy.sparse.csgraph import dijkstra

        root, graph = tree.root, tree.graph
        stops = np.flatnonzero((reach_count > 0) & (np.arange(self._n) != root))
        nodes = np.concatenate([[root], stops]).astype(np.int64)
        along = dijkstra(graph, directed=True, indices=nodes)  # [K+1, P]
        cost = along[:, nodes]
        entry = np.union1d([root], graph.indices[graph.indptr[root]:graph.indptr[root + 1]])
        to_entry = np.hypot(*(self._points_xy[entry] - robot_xy).T) / self._v_max
        cost[0] = np.min(to_entry[None, :] + along[:, entry], axis=1)
        off = ~np.isfinite(cost)  # reachable by FMM but not via G_P: the straight line (as eq. 2 does)
        if off.any():
            robot = np.asarray(robot_xy, dtype=np.float64).reshape(1, 2)
            xy = np.concatenate([robot, self._points_xy[stops]])
            straight = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) / self._v_max
            cost[off] = straight[off]
        index = {int(p): i for i, p in enumerate(nodes.tolist())}
        start = np.asarray([index[p] for p in warm if p in index and p != root], dtype=np.int64)
        order = nodes[open_tour(cost, start)]
        return np.concatenate([[root], order]) if reach_count[root] > 0 else order
