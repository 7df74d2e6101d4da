"""Alg. 1 scenario partition (Sec. 6.1): known answers on hand-built grids and invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage
from test_offline_support import DOOR_ROWS, WALL_COL, grid_from_occ, rectangles_map, square_room, two_rooms

from common.errors import ConfigError
from common.offline.distance import static_distance_m
from common.offline.partition import find_partition_points, partition_scenario, upwind_steps


def _partition(g, floor_m=0.2):
    d = static_distance_m(g)
    return d, partition_scenario(g, d, min_clearance_m=floor_m)


def _assert_invariants(g, d, p, floor_m):
    lab = p.labels
    n = p.n_partitions
    assert lab.dtype == np.int32
    assert np.all(lab[~g.free] == -1)
    # each partition contains its own x_p, and v_p = D_so(x_p) >= floor
    assert np.array_equal(lab[p.points_rc[:, 0], p.points_rc[:, 1]], np.arange(n))
    np.testing.assert_array_equal(p.v_p_m, d[p.points_rc[:, 0], p.points_rc[:, 1]])
    assert np.all(p.v_p_m >= floor_m)
    assert np.all(np.diff(p.v_p_m) <= 0)  # found in decreasing order
    # every free cell 4-connected to a partition point is labelled; the others are not
    comp, _ = ndimage.label(g.free)
    with_source = np.zeros(comp.max() + 1, dtype=bool)
    with_source[comp[p.points_rc[:, 0], p.points_rc[:, 1]]] = True
    with_source[0] = False
    assert np.array_equal(lab >= 0, with_source[comp])
    # no component with room for the robot is left without a partition point
    assert np.all(d[g.free & ~with_source[comp]] < floor_m)
    # counts, radii
    assert np.array_equal(p.cell_counts, np.bincount(lab[lab >= 0], minlength=n))
    assert np.all(p.d_min_m <= p.d_max_m + 1e-12)
    # each partition is one 4-connected region
    for k in range(n):
        _, ncomp = ndimage.label(lab == k)
        assert ncomp == 1, f"partition {k} has {ncomp} pieces"


def test_single_square_room_is_one_partition_at_the_centre():
    g = square_room(40, res=0.1)  # 3.8 m square room; corners are < 0.6 m from the walls
    d, p = _partition(g, floor_m=0.7)
    _assert_invariants(g, d, p, 0.7)
    assert p.n_partitions == 1
    centre_xy = np.array([2.0, 2.0])
    assert np.linalg.norm(p.points_xy[0] - centre_xy) <= 0.1 * math.sqrt(2) / 2 + 1e-9
    assert np.all(p.labels[g.free] == 0)
    assert p.cell_counts[0] == 38 * 38
    half_diag = math.hypot(1.85, 1.85)  # x_p to the farthest cell centre
    assert abs(p.d_max_m[0] - half_diag) <= 0.1 * math.sqrt(2) / 2 + 1e-9
    # inner radius: nearest cell touching the wall is ~1.8 m away
    assert 1.7 <= p.d_min_m[0] <= 1.85
    assert 1.8 <= p.v_p_m[0] <= 1.9


def test_square_room_with_robot_floor_adds_corner_partitions():
    g = square_room(40, res=0.1)
    d, p = _partition(g, floor_m=0.2)
    _assert_invariants(g, d, p, 0.2)
    assert p.n_partitions >= 5  # the centre plus the four corners left by the disc
    assert p.v_p_m[0] == d.max()
    assert np.all(p.cell_counts[0] > p.cell_counts[1:])


def test_two_rooms_joined_by_a_door():
    g = two_rooms()
    d, p = _partition(g)
    _assert_invariants(g, d, p, 0.2)
    left = p.points_rc[:, 1] < WALL_COL
    assert left.any() and (~left).any()
    assert np.all(d[DOOR_ROWS[0] : DOOR_ROWS[1], WALL_COL] < 0.2)  # no partition point in the door
    # the wall separates left and right partitions everywhere except through the door
    lab = p.labels
    a, b = lab[:, :-1], lab[:, 1:]
    cross = (a >= 0) & (b >= 0) & (left[np.maximum(a, 0)] != left[np.maximum(b, 0)])
    rows, cols = np.nonzero(cross)
    assert rows.size > 0
    assert np.all((rows >= DOOR_ROWS[0]) & (rows < DOOR_ROWS[1]))
    assert np.all(np.abs(cols - WALL_COL) <= 1)


def test_disc_does_not_reach_through_a_thin_wall():
    # a round room and, in the corner of its bounding square behind a wall, a small room: the
    # paper's square window x_p +- v_p would erase the small room's source; the disc does not
    r, c = np.mgrid[0:52, 0:52]
    free = np.hypot(r - 25, c - 25) <= 18
    free[39:44, 39:44] = True  # 5 x 5 cells, >= 1.9 cells of wall from the round room
    g = grid_from_occ(~free, res=0.1)
    d = static_distance_m(g)
    pts, v = find_partition_points(d, resolution_m=0.1, min_clearance_m=0.2)
    assert len(pts) == 2
    assert 39 <= pts[1, 0] < 44 and 39 <= pts[1, 1] < 44
    assert np.all(np.abs(pts[1] - pts[0]) <= v[0] / 0.1)  # inside the square window of x_p_0
    np.testing.assert_allclose(v[1], d[39:44, 39:44].max())


def test_partition_points_are_outside_earlier_discs():
    occ = np.zeros((22, 200), dtype=bool)
    occ[0, :] = occ[-1, :] = True  # a 2 m corridor, 20 m long
    g = grid_from_occ(occ, res=0.1)
    d = static_distance_m(g)
    pts, v = find_partition_points(d, resolution_m=0.1, min_clearance_m=0.2)
    gaps = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1)) * 0.1
    i, j = np.triu_indices(len(pts), 1)
    assert np.all(gaps[i, j] > v[i])
    # the corridor centre line carries a chain of ~1 m sources
    big = v > 0.9
    assert big.sum() >= 9


def test_unreachable_pocket_is_unlabelled():
    occ = np.ones((30, 40), dtype=bool)
    occ[1:29, 1:30] = False  # a room
    occ[10:12, 33:35] = False  # a sealed 2 x 2 pocket, too small for the robot
    g = grid_from_occ(occ, res=0.1)
    d, p = _partition(g)
    _assert_invariants(g, d, p, 0.2)
    assert np.all(p.labels[10:12, 33:35] == -1)
    assert np.all(p.labels[1:29, 1:30] >= 0)


def test_island_component_gets_its_own_partitions():
    occ = np.ones((30, 60), dtype=bool)
    occ[1:29, 1:29] = False
    occ[1:29, 31:59] = False  # a second room with no door
    g = grid_from_occ(occ, res=0.1)
    d, p = _partition(g)
    _assert_invariants(g, d, p, 0.2)
    assert set(np.unique(p.labels[1:29, 1:29])).isdisjoint(np.unique(p.labels[1:29, 31:59]))


def test_floor_must_be_positive():
    g = square_room(10)
    with pytest.raises(ConfigError):
        find_partition_points(static_distance_m(g), resolution_m=0.1, min_clearance_m=0.0)


def test_floor_above_every_clearance_gives_no_partition():
    g = square_room(10)
    _d, p = _partition(g, floor_m=5.0)
    assert p.n_partitions == 0 and np.all(p.labels == -1)


@st.composite
def rect_maps(draw):
    h = draw(st.integers(20, 45))
    w = draw(st.integers(20, 45))
    rects = []
    for _ in range(draw(st.integers(1, 5))):
        r0 = draw(st.integers(1, h - 4))
        c0 = draw(st.integers(1, w - 4))
        r1 = draw(st.integers(r0 + 2, h - 1))
        c1 = draw(st.integers(c0 + 2, w - 1))
        rects.append((r0, r1, c0, c1))
    res = draw(st.sampled_from([0.05, 0.1]))
    floor_m = draw(st.sampled_from([0.1, 0.2, 0.3]))
    return rectangles_map(h, w, rects, res=res), floor_m


@settings(max_examples=40, deadline=None)
@given(rect_maps())
def test_partition_invariants_on_random_rectangle_rooms(case):
    g, floor_m = case
    d, p = _partition(g, floor_m)
    _assert_invariants(g, d, p, floor_m)
    # inner radius: every cell closer to x_p than d_min belongs to the partition
    rr, cc = np.nonzero(np.ones(g.shape, dtype=bool))
    for k in range(p.n_partitions):
        dist = np.hypot(rr - p.points_rc[k, 0], cc - p.points_rc[k, 1]) * g.resolution_m
        inside = dist < p.d_min_m[k] - 1e-9
        assert np.all(p.labels[rr[inside], cc[inside]] == k)
        mine = p.labels[rr, cc] == k
        np.testing.assert_allclose(dist[mine].max(), p.d_max_m[k])


@settings(max_examples=100, deadline=None)
@given(
    h=st.integers(1, 30), w=st.integers(1, 30), levels=st.integers(1, 6), seed=st.integers(0, 2**31 - 1),
)
def test_upwind_steps_is_the_first_argmin_of_self_and_the_four_neighbours(h, w, levels, seed):
    """Known answer: the stack-of-five ``argmin`` it replaces, ties included (few levels: many ties)."""
    rng = np.random.default_rng(seed)
    time = rng.integers(0, levels, (h, w)).astype(np.float64)
    time[rng.random((h, w)) < 0.2] = np.inf
    tp = np.full((h + 2, w + 2), np.inf)
    tp[1:-1, 1:-1] = time
    cand = np.stack([time, tp[:-2, 1:-1], tp[2:, 1:-1], tp[1:-1, :-2], tp[1:-1, 2:]])
    expected = np.array([0, -w, w, -1, 1], dtype=np.intp)[np.argmin(cand, axis=0)]
    np.testing.assert_array_equal(upwind_steps(time), expected)
