"""G_P (Sec. 6.2) and the edge cost c_t = d_ij / v_max (Sec. 7.1.1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph
from test_offline_support import WALL_COL, rectangles_map, two_rooms

from common.errors import ConfigError
from common.offline.distance import static_distance_m
from common.offline.graph import adjacent_pairs, build_partition_graph
from common.offline.partition import partition_scenario


def _graph(g, floor_m=0.2):
    p = partition_scenario(g, static_distance_m(g), min_clearance_m=floor_m)
    return p, build_partition_graph(p)


def test_adjacent_pairs_known_answer():
    lab = np.array(
        [
            [0, 0, 1, -1],
            [0, 2, 1, -1],
            [-1, 2, 2, 3],
            [4, -1, -1, 3],
        ]
    )
    # 0-1, 0-2, 1-2, 2-3; 4 touches 2 and 3 only diagonally / through -1; 1-3 only diagonally
    assert adjacent_pairs(lab).tolist() == [[0, 1], [0, 2], [1, 2], [2, 3]]
    assert adjacent_pairs(np.full((3, 3), -1)).shape == (0, 2)


def _check_graph(p, gr):
    n = p.n_partitions
    assert gr.n_nodes == n
    assert np.all(gr.edges[:, 0] < gr.edges[:, 1])
    assert len({tuple(e) for e in gr.edges.tolist()}) == len(gr.edges)
    for i, nb in enumerate(gr.neighbours):
        assert list(nb) == sorted(nb)
        for j in nb:
            assert i in gr.neighbours[j]
    assert sum(len(nb) for nb in gr.neighbours) == 2 * len(gr.edges)
    expected = np.hypot(*(p.points_xy[gr.edges[:, 0]] - p.points_xy[gr.edges[:, 1]]).T)
    np.testing.assert_allclose(gr.d_ij_m, expected)
    m = gr.csr(0.5)
    assert m.shape == (n, n)
    assert (m != m.T).nnz == 0
    assert m.nnz == 2 * len(gr.edges)


def test_two_rooms_graph_joins_the_rooms_through_the_door():
    g = two_rooms()
    p, gr = _graph(g)
    _check_graph(p, gr)
    left = p.points_rc[:, 1] < WALL_COL
    cross = [(i, j) for i, j in gr.edges.tolist() if left[i] != left[j]]
    assert len(cross) >= 1
    ncomp, _ = csgraph.connected_components(gr.csr(0.5), directed=False)
    assert ncomp == 1


def test_edge_cost_is_distance_over_speed():
    _p, gr = _graph(two_rooms())
    np.testing.assert_allclose(gr.edge_cost_s(0.5), gr.d_ij_m / 0.5)
    m = gr.csr(0.25).tocoo()
    d = dict(zip(zip(m.row.tolist(), m.col.tolist(), strict=True), m.data.tolist(), strict=True))
    for (i, j), dij in zip(gr.edges.tolist(), gr.d_ij_m.tolist(), strict=True):
        assert d[(i, j)] == pytest.approx(dij / 0.25)
        assert d[(j, i)] == pytest.approx(dij / 0.25)
    with pytest.raises(ConfigError):
        gr.edge_cost_s(0.0)
    # Dijkstra over c_t: the farthest partition is reached at a finite cost
    dist = csgraph.dijkstra(gr.csr(0.5), indices=0)
    assert np.all(np.isfinite(dist)) and dist[0] == 0


def test_disconnected_rooms_give_a_disconnected_graph():
    g = rectangles_map(30, 61, [(1, 29, 1, 29), (1, 29, 32, 60)])
    p, gr = _graph(g)
    _check_graph(p, gr)
    ncomp, _ = csgraph.connected_components(gr.csr(0.5), directed=False)
    assert ncomp == 2


@settings(max_examples=25, deadline=None)
@given(
    h=st.integers(20, 40),
    w=st.integers(30, 60),
    cut=st.floats(0.3, 0.7),
    door=st.integers(2, 8),
)
def test_connected_map_gives_connected_symmetric_graph(h, w, cut, door):
    col = int(w * cut)
    door = min(door, h - 4)
    g = rectangles_map(h, w, [(1, h - 1, 1, col), (1, h - 1, col + 1, w - 1), (2, 2 + door, col, col + 1)])
    p, gr = _graph(g, floor_m=0.1)
    _check_graph(p, gr)
    ncomp, _ = csgraph.connected_components(gr.csr(1.0), directed=False)
    assert ncomp == 1
