"""Standpoints (common.planning.standpoints): who sees what on the static map, and the tried discs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.errors import ConfigError
from common.grid import GridMap
from common.planning.standpoints import StandpointConfig, TriedStandpoints, Viewsheds, farthest_point_sample


def walled(h=40, w=60, res=0.05):
    free = np.zeros((h, w), bool)
    free[1:-1, 1:-1] = True
    free[5:35, 30] = False  # a wall in the middle, open above and below
    return GridMap("t", free=free, occupied=~free, resolution_m=res)


def test_a_wall_hides_what_lies_straight_behind_it_and_range_limits_the_rest():
    grid = walled()
    views = Viewsheds(grid, visibility_range_m=5.0, cfg=StandpointConfig())
    cells = np.array([[20, 40], [20, 10], [1, 31], [20, 29]])  # behind, open, round the end, before
    np.testing.assert_array_equal(views.seen_from((20, 20), cells), [False, True, True, True])
    near = Viewsheds(grid, visibility_range_m=0.5, cfg=StandpointConfig())  # 10 cells
    np.testing.assert_array_equal(near.seen_from((20, 20), cells), [False, True, False, True])


def gap_beside_a_box(res=0.05):
    """A 3 x 3 m room; a box fills the lower right but for a 0.15 m gap between it and the east
    wall: the gap is seen down its length from in line with it, and from nowhere 0.25 m aside."""
    free = np.zeros((60, 60), bool)
    free[1:-1, 1:-1] = True
    free[1:41, 40:56] = False  # the box; the gap is columns 56-58, rows 1-40
    return GridMap("t", free=free, occupied=~free, resolution_m=res), free


def test_a_view_lost_within_the_stopping_disc_is_not_a_view():
    grid, free = gap_beside_a_box()
    gap = np.array([[5, 57], [10, 57], [20, 57]])
    exact = Viewsheds(grid, visibility_range_m=5.0, cfg=StandpointConfig(stop_radius_m=0.0), cspace=free)
    disc = Viewsheds(grid, visibility_range_m=5.0, cfg=StandpointConfig(), cspace=free)
    in_line = (50, 57)  # above the gap's mouth
    assert exact.seen_from(in_line, gap).all()
    # 0.25 m west of it (5 cells) the box hides the gap; the disc's view is what every stop sees
    assert not exact.seen_from((50, 52), gap).any()
    assert not disc.seen_from(in_line, gap).any()
    # the same answer from the group's side (the sweeps cast from the gap's cells)
    assert exact.seers(gap, np.array([in_line]))[0] == 3
    assert disc.seers(gap, np.array([in_line]))[0] == 0
    # where nothing occludes within the disc, the disc sees what the cell sees
    open_cells = np.array([[50, 20], [45, 10], [55, 30]])
    np.testing.assert_array_equal(disc.seen_from((50, 25), open_cells), exact.seen_from((50, 25), open_cells))
    assert disc.seers(open_cells, np.array([[50, 25]]))[0] == 3
    # without a C-space mask the disc is not known: the cell's own view
    assert Viewsheds(grid, visibility_range_m=5.0, cfg=StandpointConfig()).seen_from(in_line, gap).all()


def test_seers_count_the_samples_each_candidate_sees():
    grid = walled()
    views = Viewsheds(grid, visibility_range_m=5.0, cfg=StandpointConfig(samples=4))
    group = np.array([[20, 35], [21, 35], [22, 35], [23, 35]])  # right of the wall
    cand = np.array([[20, 40], [20, 20], [2, 32]])
    got = views.seers(group, cand)
    assert got[0] == 4 and got[1] == 0 and got[2] >= 1


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12))
def test_farthest_point_sample_is_spread_and_distinct(seed, k):
    pts = np.random.default_rng(seed).integers(0, 50, size=(40, 2))
    idx = farthest_point_sample(pts, k)
    assert idx[0] == 0 and len(set(idx.tolist())) == len(idx) <= k
    if len(idx) < k:  # stopped early: every point coincides with a sample
        d = ((pts[:, None, :] - pts[idx][None, :, :]) ** 2).sum(-1).min(axis=1)
        assert (d == 0).all()


def test_tried_disc_known_answer():
    tried = TriedStandpoints((21, 21), resolution_m=0.1, radius_m=0.3)  # 3 cells
    tried.mark((10, 10))
    m = tried.flat.reshape(21, 21)
    rr, cc = np.nonzero(m)
    assert m.sum() == 29  # the lattice points within 3 cells of the centre
    assert np.hypot(rr - 10, cc - 10).max() <= 3.0
    tried.reset()
    assert not tried.flat.any()


@pytest.mark.parametrize(
    "kw",
    [
        dict(standpoint_range_m=0.0), dict(tried_radius_m=-1), dict(beams=0), dict(samples=True),
        dict(stop_radius_m=-0.1), dict(stop_radius_m=float("nan")), dict(stop_radius_m=True),
    ],
)
def test_config_rejects_bad_values(kw):
    with pytest.raises(ConfigError):
        StandpointConfig(**kw)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_seers_memo_answers_as_a_fresh_computation(seed):
    grid, free = gap_beside_a_box()
    rng = np.random.default_rng(seed)
    free_rc = np.argwhere(free)
    group = free_rc[rng.choice(free_rc.shape[0], 6, replace=False)]
    cand = free_rc[rng.choice(free_rc.shape[0], 40, replace=False)]
    near = tuple(free_rc[rng.integers(free_rc.shape[0])])
    views = Viewsheds(grid, visibility_range_m=3.0, cfg=StandpointConfig(samples=3), cspace=free)
    first = views.seers(group, cand, near_rc=near)
    first[:] = -1  # the caller owns its answer: the memo keeps its own copy
    again = views.seers(group, cand, near_rc=near)
    fresh = Viewsheds(grid, visibility_range_m=3.0, cfg=StandpointConfig(samples=3), cspace=free)
    np.testing.assert_array_equal(again, fresh.seers(group, cand, near_rc=near))
    assert (again >= 0).all() and (again <= 3).all()
    # another candidate set is another question
    np.testing.assert_array_equal(views.seers(group, cand[:10], near_rc=near), again[:10])
