"""Adjacency graph G_P of the partitions (paper Sec. 6.2, Fig. 9) and its edge cost (Sec. 7.1.1).

Partitions i and j are adjacent when a cell of i and a cell of j are 4-neighbours (found by
comparing the label array with its one-cell shifts). Each edge (i < j) carries ``d_ij_m``, the
Euclidean distance between the partition points x_p_i and x_p_j, and the travel cost of
Sec. 7.1.1 is ``c_t = d_ij / v_max`` (``edge_cost_s``). ``csr`` gives the symmetric sparse matrix
that ``scipy.sparse.csgraph.dijkstra`` takes to build the tree T_G.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from common.errors import ConfigError
from common.offline.partition import Partitioning


@dataclass(frozen=True, eq=False)
class PartitionGraph:
    """G_P: nodes are partition indices 0..P-1."""

    edges: np.ndarray  # int64 [E, 2]: adjacent partitions (i, j), i < j, sorted
    d_ij_m: np.ndarray  # float64 [E]: Euclidean distance between x_p_i and x_p_j, metres
    neighbours: tuple[tuple[int, ...], ...]  # [P]: sorted adjacent partitions of each node

    @property
    def n_nodes(self) -> int:
        return len(self.neighbours)

    def edge_cost_s(self, v_max_mps: float) -> np.ndarray:
        """Sec. 7.1.1: c_t = d_ij / v_max per edge, seconds."""
        if not (math.isfinite(v_max_mps) and v_max_mps > 0):
            raise ConfigError(f"v_max_mps must be a positive number, got {v_max_mps!r}")
        return self.d_ij_m / float(v_max_mps)

    def csr(self, v_max_mps: float) -> sparse.csr_matrix:
        """Symmetric [P, P] sparse matrix of the edge costs c_t (seconds) for scipy's Dijkstra.

        A zero-length edge (cannot happen for distinct partition points) would be dropped by
        scipy's sparse format, so costs are floored at a tiny positive value.
        """
        n = self.n_nodes
        cost = np.maximum(self.edge_cost_s(v_max_mps), 1e-12)
        i, j = self.edges[:, 0], self.edges[:, 1]
        m = sparse.coo_matrix(
            (np.concatenate([cost, cost]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)
        )
        return m.tocsr()


def adjacent_pairs(labels: np.ndarray) -> np.ndarray:
    """Unique pairs (i < j) of labels (>= 0) that are 4-neighbours somewhere in ``labels``: int64 [E, 2]."""
    lab = np.asarray(labels)
    a = np.concatenate([lab[:, :-1].ravel(), lab[:-1, :].ravel()]).astype(np.int64)
    b = np.concatenate([lab[:, 1:].ravel(), lab[1:, :].ravel()]).astype(np.int64)
    keep = (a >= 0) & (b >= 0) & (a != b)
    lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    if lo.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    base = int(hi.max()) + 1
    code = np.unique(lo * base + hi)
    return np.stack([code // base, code % base], axis=1)


def build_partition_graph(partitions: Partitioning) -> PartitionGraph:
    """Sec. 6.2: G_P from the partition labels; d_ij from the partition points (world metres)."""
    n = partitions.n_partitions
    edges = adjacent_pairs(partitions.labels)
    pxy = partitions.points_xy
    d_ij = np.hypot(*(pxy[edges[:, 0]] - pxy[edges[:, 1]]).T) if len(edges) else np.zeros(0)
    both = np.concatenate([edges, edges[:, ::-1]])
    order = np.lexsort((both[:, 1], both[:, 0]))
    both = both[order]
    starts = np.searchsorted(both[:, 0], np.arange(n + 1))
    nb = both[:, 1].tolist()
    neighbours = tuple(tuple(nb[starts[k] : starts[k + 1]]) for k in range(n))
    edges.setflags(write=False)
    d_ij = np.asarray(d_ij, dtype=np.float64)
    d_ij.setflags(write=False)
    return PartitionGraph(edges=edges, d_ij_m=d_ij, neighbours=neighbours)
