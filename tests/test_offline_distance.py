"""D_so (Sec. 6.1, Alg. 1 line 1): known answers and bounds."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage
from test_offline_support import grid_from_occ, square_room

from common.offline.distance import static_distance_m


def test_wall_adjacent_cell_is_half_a_cell_from_the_surface():
    occ = np.zeros((12, 30), dtype=bool)
    occ[0, :] = occ[-1, :] = True  # a corridor of 10 free rows between two walls, open at the ends
    g = grid_from_occ(occ, res=0.1)
    d = static_distance_m(g)
    col = d[:, 15]
    assert col[0] == 0.0 and col[-1] == 0.0
    # rows 1..10: distance to the nearer wall surface = (k + 0.5) cells
    expected = (np.minimum(np.arange(1, 11) - 1, 10 - np.arange(1, 11)) + 0.5) * 0.1
    np.testing.assert_allclose(col[1:11], expected, atol=1e-9)


def test_map_edge_counts_as_blocked():
    g = grid_from_occ(np.zeros((9, 9), dtype=bool), res=0.2)
    d = static_distance_m(g)
    np.testing.assert_allclose(d[0, 4], 0.1, atol=1e-9)
    # 4.5 cells from every edge; FMM underestimates (conservatively) where fronts meet, < 0.3 cell
    assert 0.9 - 0.3 * 0.2 <= d[4, 4] <= 0.9 + 1e-9
    assert np.all(d > 0)


def test_all_blocked_is_zero():
    d = static_distance_m(grid_from_occ(np.ones((5, 6), dtype=bool)))
    assert d.shape == (5, 6) and not d.any()


def test_square_room_centre():
    g = square_room(22, res=0.1)  # 20 x 20 free cells
    d = static_distance_m(g)
    assert d.max() == d[10, 10] or abs(d.max() - d[10, 10]) < 1e-9
    assert 0.95 - 0.03 <= d[10, 10] <= 0.95 + 1e-9  # on the medial axis FMM is < 0.3 cell low
    np.testing.assert_allclose(d[10, 5], 0.45, atol=1e-9)  # off the medial axis: exact


@settings(max_examples=30, deadline=None)
@given(
    occ=st.lists(st.lists(st.booleans(), min_size=12, max_size=12), min_size=10, max_size=10),
    res=st.sampled_from([0.05, 0.1, 0.25]),
)
def test_distance_bounds(occ, res):
    occ = np.array(occ, dtype=bool)
    occ[0, 0] = True
    occ[5, 5] = False
    g = grid_from_occ(occ, res=res)
    d = static_distance_m(g)
    assert np.all(d[occ] == 0)
    assert np.all(d[~occ] >= 0.5 * res - 1e-12)
    # never farther than the nearest blocked cell centre (outside the grid counts as blocked)
    padded = np.pad(~occ, 1, constant_values=False)
    edt = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * res
    assert np.all(d[~occ] <= edt[~occ] + 1e-9)
