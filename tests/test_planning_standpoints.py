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
    "kw", [dict(standpoint_range_m=0.0), dict(tried_radius_m=-1), dict(beams=0), dict(samples=True)]
)
def test_config_rejects_bad_values(kw):
    with pytest.raises(ConfigError):
        StandpointConfig(**kw)
