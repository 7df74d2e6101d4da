"""Alg. 3 lines 4-7 (Fig. 13), density (eq. 6), memory modes (Sec. 8.2.4), projection (Sec. 8.3.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from test_perception_support import room_grid

from common.errors import ConfigError
from common.grid import GridMap
from common.perception.dynamic_areas import (
    DynamicAreaBuilder,
    DynamicAreaConfig,
    projected_obstacles,
    rasterize_polygon,
)
from common.perception.tracking import Track
from common.perception.visibility import VisibleRegion

GRID = room_grid(60, 120, 0.1)  # 12 m x 6 m room
SEE_ALL = VisibleRegion(slice(0, 60), slice(0, 120), GRID.free.copy(), GRID)
SEE_NONE = VisibleRegion.empty(GRID)


def see_box(x0, x1, y0, y1, grid: GridMap = GRID) -> VisibleRegion:
    x, y = grid.cell_centres_xy()
    return VisibleRegion(slice(0, grid.shape[0]), slice(0, grid.shape[1]),
                         grid.free & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1), grid)


def mk(tid, traj, *, alive=True, visible=True, vel=(0.0, 0.0), radius=0.3, rev=0, t0=0.0) -> Track:
    traj = np.asarray(traj, dtype=float).reshape(-1, 2)
    stamps = t0 + 0.1 * np.arange(traj.shape[0])
    return Track(tid, traj, stamps, traj[-1].copy(), np.asarray(vel, float), radius, visible, alive, 0,
                 rev if rev else traj.shape[0], float(stamps[-1]))


def line(x0, y0, x1, y1, n=20):
    return np.stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)], axis=1)


def build(tracks, region=SEE_NONE, **cfg):
    return DynamicAreaBuilder(GRID, DynamicAreaConfig(**cfg)).update(tracks, region=region)


def test_rasterize_polygon_known_cells():
    grid = room_grid(10, 10, 0.1)
    cells = rasterize_polygon(grid, shapely.box(0.1, 0.1, 0.3, 0.3))
    assert cells.dtype == np.int32
    assert sorted(map(tuple, cells.tolist())) == [(1, 1), (1, 2), (2, 1), (2, 2)]
    # wall cells are dropped unless asked
    assert rasterize_polygon(grid, shapely.box(0.0, 0.0, 0.3, 0.3)).shape[0] == 4
    assert rasterize_polygon(grid, shapely.box(0.0, 0.0, 0.3, 0.3), free_only=False).shape[0] == 9
    assert rasterize_polygon(grid, shapely.box(5.0, 5.0, 6.0, 6.0)).shape == (0, 2)
    # rotated grid: the same cells in world coordinates
    rot = GridMap("rot", grid.free, grid.occupied, 0.1, (1.0, 1.0), math.pi / 2)
    poly = shapely.Polygon(rot.world_from_grid(np.array([[1, 1], [3, 1], [3, 3], [1, 3]])))
    assert sorted(map(tuple, rasterize_polygon(rot, poly).tolist())) == [(1, 1), (1, 2), (2, 1), (2, 2)]


def test_standing_person_has_a_footprint_area():
    (a,) = build([mk(3, [(2.0, 2.0)])])
    assert a.area_id == 3 and a.track_ids == (3,) and a.n_obstacles == 1
    assert a.polygon.area == pytest.approx(math.pi * 0.09, rel=0.1)
    assert a.area_cells == pytest.approx(math.pi * 0.09 / 0.01, rel=0.15)
    assert a.density == pytest.approx(1.0, abs=0.05)
    assert a.cells_rc.shape[0] > a.area_cells  # the 0.3 m margin enlarges what is blocked


@pytest.mark.parametrize(("o_th", "dense"), [(0.0, True), (0.1, True), (1.0, False)])
def test_density_of_a_one_person_area(o_th, dense):
    # 2 m walk: |A| ~ 2 * 0.6 + pi 0.09 = 1.48 m2; footprint 0.28 m2 -> density ~ 0.19
    (a,) = build([mk(0, line(2.0, 3.0, 4.0, 3.0))], o_th=o_th)
    assert a.n_do_cells == pytest.approx(28, abs=4)
    assert a.density == pytest.approx(a.n_do_cells / a.area_cells)
    assert 0.15 < a.density < 0.23
    assert a.dense is dense
    # a long walk dilutes the same person below 10 %
    (b,) = build([mk(0, line(1.0, 3.0, 8.0, 3.0))], o_th=0.1)
    assert b.density < 0.1 and not b.dense


def test_dead_or_outside_tracks_do_not_count():
    walk = mk(0, line(2.0, 3.0, 4.0, 3.0), alive=False, visible=False)
    (a,) = build([walk])
    assert a.n_obstacles == 0 and a.n_do_cells == 0 and a.density == 0.0 and not a.dense
    (a,) = build([walk], o_th=0.0)
    assert not a.dense  # density 0 is not > 0


def test_overlapping_hulls_merge_and_separate_ones_do_not():
    crossing = [mk(4, line(2.0, 2.0, 4.0, 4.0)), mk(2, line(2.0, 4.0, 4.0, 2.0))]
    (a,) = build(crossing)
    assert a.area_id == 2 and a.track_ids == (2, 4) and a.n_obstacles == 2
    hull = shapely.MultiPoint(np.vstack([t.trajectory_xy for t in crossing])).convex_hull.buffer(0.3)
    assert a.polygon.symmetric_difference(hull).area < 0.05 * hull.area
    apart = build([mk(0, line(1.0, 1.0, 2.0, 1.0)), mk(1, line(6.0, 4.0, 8.0, 4.0))])
    assert [x.track_ids for x in apart] == [(0,), (1,)]


def test_merging_iterates_until_no_overlap():
    # A and B overlap; C touches neither, but lies inside the hull of A + B
    a = mk(0, line(1.0, 1.0, 1.0, 5.0))
    b = mk(1, line(1.4, 5.0, 6.0, 5.0))
    c = mk(2, [(3.5, 3.5)])
    assert len(build([a, c])) == 2 and len(build([b, c])) == 2
    (m,) = build([a, b, c])
    assert m.track_ids == (0, 1, 2) and m.n_obstacles == 3


def test_every_area_cell_is_free_and_caching_returns_the_same_cells():
    grid = room_grid(60, 120, 0.1, boxes=[(25, 35, 50, 60)])  # a pillar inside the walk
    builder = DynamicAreaBuilder(grid, DynamicAreaConfig())
    tracks = [mk(0, line(4.0, 2.0, 7.0, 4.0))]
    (a,) = builder.update(tracks, region=SEE_NONE)
    assert grid.free[a.cells_rc[:, 0], a.cells_rc[:, 1]].all()
    (b,) = builder.update(tracks, region=SEE_NONE)
    assert b.cells_rc is a.cells_rc
    # a new point inside the old hull: same polygon, no new raster
    t2 = mk(0, np.vstack([tracks[0].trajectory_xy, [[5.5, 3.0]]]))
    (c,) = builder.update([t2], region=SEE_NONE)
    assert c.cells_rc is a.cells_rc


def test_keep_all_returns_everything():
    gone = mk(0, line(2.0, 2.0, 4.0, 2.0), alive=False, visible=False)
    assert len(build([gone], SEE_ALL, memory_mode="keep_all")) == 1


def test_mode_ii_hides_an_empty_area_on_sight_and_restores_it():
    b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode="forget_empty_areas"))
    walk = line(2.0, 2.0, 4.0, 2.0)
    (a,) = b.update([mk(0, walk)], region=SEE_ALL)  # person visible inside: shown
    assert a.in_sight
    gone = mk(0, walk, alive=False, visible=False)
    assert b.update([gone], region=see_box(6, 12, 0, 6)) != ()  # area not in sight yet: kept
    assert b.update([gone], region=SEE_ALL) == ()  # seen empty: hidden
    assert len(b.hidden_areas) == 1 and b.hidden_areas[0].in_sight
    assert b.update([gone], region=SEE_NONE) == ()  # stays forgotten out of sight
    # somebody is seen inside again: the area (with the old points) is back
    back = b.update([gone, mk(1, [(3.0, 2.0)])], region=SEE_ALL)
    assert len(back) == 1 and back[0].track_ids == (0, 1)
    assert back[0].polygon.area > 1.0  # the old walk is still part of it


def test_mode_iii_forgets_for_good():
    b = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode="forget_all"))
    walk = line(2.0, 2.0, 4.0, 2.0)
    b.update([mk(0, walk)], region=SEE_ALL)
    gone = mk(0, walk, alive=False, visible=False)
    assert b.update([gone], region=SEE_ALL) == ()
    assert b.forgotten_track_ids == (0,)
    assert b.update([gone], region=SEE_NONE) == ()  # the points are gone too
    back = b.update([gone, mk(1, [(3.0, 2.0)], t0=5.0)], region=SEE_ALL)
    assert len(back) == 1 and back[0].track_ids == (1,)
    assert back[0].polygon.area < 0.4  # only the new person's footprint
    # compare: mode (ii) would restore the whole walk
    b2 = DynamicAreaBuilder(GRID, DynamicAreaConfig(memory_mode="forget_empty_areas"))
    b2.update([gone], region=SEE_ALL)
    assert b2.update([gone, mk(1, [(3.0, 2.0)], t0=5.0)], region=SEE_ALL)[0].polygon.area > 1.0


def test_mode_iv_hides_areas_in_sight_only():
    cfg = dict(memory_mode="forget_in_sight")
    left = mk(0, line(1.0, 2.0, 3.0, 2.0))  # visible person inside
    right = mk(1, line(8.0, 4.0, 10.0, 4.0), alive=False, visible=False)
    shown = build([left, right], see_box(0, 5, 0, 6), **cfg)
    assert [a.track_ids for a in shown] == [(1,)]
    assert len(build([left, right], SEE_NONE, **cfg)) == 2
    assert build([left, right], SEE_ALL, **cfg) == ()


def test_projection_adds_predicted_points():
    walker = mk(0, line(2.0, 3.0, 3.0, 3.0), vel=(1.0, 0.0))
    (plain,) = build([walker])
    (proj,) = build([walker], projection_s=2.0, projection_step_s=0.5)
    assert not plain.polygon.contains(shapely.Point(4.9, 3.0))
    assert proj.polygon.contains(shapely.Point(4.9, 3.0))
    assert proj.n_do_cells > 3 * plain.n_do_cells  # the predicted discs count as occupied
    two_s = DynamicAreaConfig(projection_s=2.0, projection_step_s=0.5)
    ob = projected_obstacles([walker], grid=GRID, cfg=two_s)
    np.testing.assert_allclose(ob.points_xy[:, 0], [3.0, 3.5, 4.0, 4.5, 5.0])
    np.testing.assert_array_equal(ob.predicted, [False, True, True, True, True])
    # predictions stop at the wall (x = 11.9)
    ob = projected_obstacles([mk(0, [(11.0, 3.0)], vel=(1.0, 0.0))], grid=GRID,
                             cfg=DynamicAreaConfig(projection_s=3.0, projection_step_s=0.5))
    assert ob.points_xy[:, 0].max() < 11.9 and ob.points_xy.shape[0] == 2
    # not projected when not visible
    hidden = mk(0, line(2.0, 3.0, 3.0, 3.0), vel=(1.0, 0.0), visible=False)
    assert projected_obstacles([hidden], grid=GRID, cfg=two_s).points_xy.shape == (1, 2)


def test_config_validation():
    for bad in (dict(o_th=1.5), dict(memory_mode="nope"), dict(margin_m=-1), dict(projection_step_s=0),
                dict(in_sight_fraction=1.0)):
        with pytest.raises(ConfigError):
            DynamicAreaConfig(**bad)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.tuples(st.floats(0.3, 11.7), st.floats(0.3, 5.7)), min_size=1, max_size=6),
                min_size=1, max_size=6))
def test_areas_are_free_disjoint_and_cover_every_track(trajs):
    grid = room_grid(60, 120, 0.1, boxes=[(20, 40, 40, 45)])
    tracks = [mk(i, t) for i, t in enumerate(trajs)]
    builder = DynamicAreaBuilder(grid, DynamicAreaConfig(memory_mode="keep_all"))
    areas = builder.update(tracks, region=SEE_NONE)
    for a in areas:
        assert a.cells_rc.dtype == np.int32
        assert grid.free[a.cells_rc[:, 0], a.cells_rc[:, 1]].all()
        assert a.area_cells >= 1 and 0.0 <= a.density <= 1.0 + 1e-9
        assert a.area_id == min(a.track_ids)
    ids = [i for a in areas for i in a.track_ids]
    assert sorted(ids) == list(range(len(tracks)))
    for i, a in enumerate(areas):
        for b in areas[i + 1 :]:
            assert not a.polygon.intersects(b.polygon)


@settings(max_examples=40, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(-1.0, 13.0), st.floats(-1.0, 7.0)), min_size=1, max_size=8),
       radius=st.floats(0.05, 1.0), yaw=st.sampled_from([0.0, 0.5, math.pi / 2]))
def test_convex_scanline_raster_matches_contains_xy(pts, radius, yaw):
    from common.perception.dynamic_areas import _cells_of, _raster_convex

    grid = GridMap("g", GRID.free, GRID.occupied, 0.1, (0.3, -0.2), yaw)
    poly = shapely.MultiPoint(pts).convex_hull.buffer(radius, quad_segs=4)
    ref = {tuple(c) for c in rasterize_polygon(grid, poly).tolist()}
    out = _raster_convex(grid, poly)
    got = set() if out is None else {tuple(c) for c in _cells_of(*out).tolist()}
    # identical up to cells whose centre lies (numerically) on the boundary
    for r, c in ref ^ got:
        centre = grid.points_from_cells(np.array([[r, c]]))[0]
        assert poly.exterior.distance(shapely.Point(centre)) < 1e-6


def test_a_track_out_of_sight_ages_out_of_the_density_after_the_horizon():
    """A person last seen 31 s ago (horizon 30 s) no longer makes its area dense; seen 29 s ago it
    still does; one in sight always counts; without a clock (now_s None) nothing ages."""
    stand = mk(0, line(3.0, 3.0, 3.1, 3.0, n=2), alive=True, visible=False)  # last seen at t = 0.1 s
    builder = DynamicAreaBuilder(GRID, DynamicAreaConfig(o_th=0.10))
    (fresh,) = builder.update([stand], region=SEE_NONE, now_s=29.1)
    cfg = DynamicAreaConfig(o_th=0.10)
    (aged,) = DynamicAreaBuilder(GRID, cfg).update([stand], region=SEE_NONE, now_s=31.1)
    (no_clock,) = DynamicAreaBuilder(GRID, cfg).update([stand], region=SEE_NONE)
    assert fresh.n_obstacles == 1 and fresh.dense
    assert aged.n_obstacles == 0 and aged.n_do_cells == 0 and not aged.dense
    assert no_clock.n_obstacles == 1
    seen = mk(0, line(3.0, 3.0, 3.1, 3.0, n=2), alive=True, visible=True)
    (in_sight,) = DynamicAreaBuilder(GRID, cfg).update([seen], region=SEE_NONE, now_s=500.0)
    assert in_sight.n_obstacles == 1
