"""Visible region x_v from a scan, and the monitored map (Sec. 5.1, Sec. 8.1.4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_perception_support import cast_scan, room_grid

from common.errors import ConfigError
from common.geometry import Pose2D
from common.grid import GridMap
from common.perception.visibility import CastRegion, ObservedMap, VisibleRegion, cast_region, visible_region
from common.scan import LaserScan


def centres(grid: GridMap):
    return grid.cell_centres_xy()


def test_empty_room_is_seen_whole():
    grid = room_grid(40, 60, 0.1)
    pose = Pose2D(3.0, 2.0, 0.4)
    reg = visible_region(cast_scan(grid, pose), pose, grid=grid, range_m=30.0)
    np.testing.assert_array_equal(reg.full(grid.shape), grid.free)


def test_nothing_behind_a_box():
    # box occupying x in [3.0, 3.5), y in [1.8, 2.2): rows 18..21, cols 30..34
    grid = room_grid(40, 60, 0.1, boxes=[(18, 22, 30, 35)])
    pose = Pose2D(1.0, 2.0, 0.0)
    vis = visible_region(cast_scan(grid, pose), pose, grid=grid, range_m=30.0).full()
    x, y = centres(grid)
    behind = (x > 3.6) & (np.abs(y - 2.0) < 0.1 * (x - 1.0) / 2.0)  # well inside the shadow
    assert behind.sum() > 30 and not vis[behind].any()
    beside = (x > 3.6) & (np.abs(y - 2.0) > 0.3 * (x - 1.0) / 2.0 + 0.2) & grid.free
    assert beside.sum() > 100 and vis[beside].all()
    assert vis[20, 29]  # the free cell right in front of the box's face
    assert not vis[~grid.free].any()


def test_half_fov_sees_only_the_front_half():
    grid = room_grid(40, 60, 0.1)
    pose = Pose2D(3.0, 2.0, 0.0)  # facing +x
    scan = cast_scan(grid, pose, n_beams=361, fov_rad=math.pi)
    assert not scan.covers_full_circle()
    vis = visible_region(scan, pose, grid=grid, range_m=30.0).full()
    x, _ = centres(grid)
    assert not vis[x < 2.9].any()
    np.testing.assert_array_equal(vis[x > 3.1], grid.free[x > 3.1])


def test_270_fov_misses_the_back_quarter():
    grid = room_grid(40, 60, 0.1)
    pose = Pose2D(3.0, 2.0, math.pi / 2)  # facing +y: the blind quarter is around -y
    scan = cast_scan(grid, pose, n_beams=541, fov_rad=1.5 * math.pi)
    vis = visible_region(scan, pose, grid=grid, range_m=30.0).full()
    x, y = centres(grid)
    bearing = np.arctan2(y - 2.0, x - 3.0)  # world
    rel = (bearing - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi
    near_r = np.hypot(x - 3.0, y - 2.0) > 0.2
    assert not vis[near_r & (np.abs(rel) > 0.75 * math.pi + 0.05)].any()
    inside = near_r & (np.abs(rel) < 0.75 * math.pi - 0.05) & grid.free
    assert vis[inside].all()


def test_range_limit_and_people_occlude():
    grid = room_grid(40, 60, 0.1)
    pose = Pose2D(1.0, 2.0, 0.0)
    scan = cast_scan(grid, pose, discs_xy=[(2.0, 2.0)], disc_radius_m=0.3)
    vis = visible_region(scan, pose, grid=grid, range_m=3.0).full()
    x, y = centres(grid)
    d = np.hypot(x - 1.0, y - 2.0)
    assert not vis[d > 3.0].any()
    assert not vis[(x > 2.4) & (np.abs(y - 2.0) < 0.1)].any()  # behind the person
    assert vis[(d < 3.0) & (x < 1.0) & grid.free].all()  # behind the robot, nothing occludes


def test_rotated_grid_and_reversed_scan_agree():
    grid = room_grid(30, 40, 0.1, boxes=[(10, 14, 20, 24)])
    pose = Pose2D(1.0, 1.5, 0.3)
    scan = cast_scan(grid, pose)
    base = visible_region(scan, pose, grid=grid, range_m=10.0).full()
    # the same map rotated by 90 deg about a shifted origin, and the pose transformed with it
    yaw = math.pi / 2
    rot = GridMap("rot", grid.free, grid.occupied, 0.1, (5.0, -2.0), yaw)
    p_w = rot.world_from_grid(grid.grid_from_world(np.array([[pose.x_m, pose.y_m]])))[0]
    rpose = Pose2D(float(p_w[0]), float(p_w[1]), pose.yaw_rad + yaw)
    np.testing.assert_array_equal(visible_region(scan, rpose, grid=rot, range_m=10.0).full(), base)
    # beams listed in the opposite order (negative increment) see the same
    n = scan.beam_count
    rev = LaserScan(0.0, scan.angle_min_rad + scan.angle_increment_rad * (n - 1), -scan.angle_increment_rad,
                    scan.ranges_m[::-1].copy(), scan.range_min_m, scan.range_max_m)
    np.testing.assert_array_equal(visible_region(rev, pose, grid=grid, range_m=10.0).full(), base)


def test_laser_mount_offset_moves_the_origin():
    grid = room_grid(30, 40, 0.1, boxes=[(0, 30, 19, 21)])  # a full-height wall at x in [1.9, 2.1)
    pose = Pose2D(1.7, 1.5, 0.0)
    laser = Pose2D(0.6, 0.0, 0.0)  # on the other side of the wall
    truth = cast_scan(grid, pose.compose(laser))
    scan = LaserScan(0.0, truth.angle_min_rad, truth.angle_increment_rad, truth.ranges_m, 0.05, 30.0, laser)
    vis = visible_region(scan, pose, grid=grid, range_m=10.0).full()
    x, _ = centres(grid)
    assert not vis[x < 1.9].any() and vis[(x > 2.1) & grid.free].all()


def test_nan_beams_see_nothing_and_bad_range_raises():
    grid = room_grid(20, 20, 0.1)
    pose = Pose2D(1.0, 1.0, 0.0)
    scan = LaserScan(0.0, -math.pi, 2 * math.pi / 90, np.full(90, np.nan, dtype=np.float32))
    assert visible_region(scan, pose, grid=grid, range_m=5.0).count <= 1
    with pytest.raises(ConfigError):
        visible_region(scan, pose, grid=grid, range_m=0.0)


def test_region_helpers():
    grid = room_grid(20, 20, 0.1)
    mask = np.zeros((3, 4), dtype=bool)
    mask[1, 2] = True
    reg = VisibleRegion(slice(5, 8), slice(2, 6), mask, grid)
    full = reg.full()
    assert full.sum() == 1 and full[6, 4]
    xy = grid.points_from_cells(np.array([[6, 4], [6, 3], [0, 0], [50, 50]]))
    np.testing.assert_array_equal(reg.contains_xy(xy), [True, False, False, False])
    groups = [np.array([[6, 4], [6, 5], [7, 4], [7, 5]]), np.array([[0, 0], [1, 1]]), np.zeros((0, 2), int)]
    assert reg.count_cells_in(groups).tolist() == [1, 0, 0]
    assert reg.count_cells_in([]).shape == (0,)
    assert VisibleRegion.empty(grid).count == 0
    with pytest.raises(ValueError):
        VisibleRegion(slice(0, 2), slice(0, 2), np.zeros((3, 3), bool))


def test_observed_map_counts_and_discards():
    grid = room_grid(20, 20, 0.1)
    target = grid.free.copy()
    target[:, 15:] = False
    om = ObservedMap(grid, target)
    mask = np.ones((5, 20), dtype=bool)
    reg = VisibleRegion(slice(1, 6), slice(0, 20), mask & grid.free[1:6], grid)
    n = om.update(reg)
    assert n == int((target[1:6]).sum()) == 5 * 14
    assert om.update(reg) == 0
    assert om.monitored_ratio == pytest.approx(n / target.sum())
    d = np.zeros(grid.shape, bool)
    d[3:8, :] = True
    assert om.discard(d) == 2 * 14  # rows 6, 7 only: rows 3-5 are observed
    assert om.discard(d) == 0
    np.testing.assert_array_equal(om.remaining, target & ~om.observed & ~om.discarded)
    assert om.remaining.sum() == target.sum() - n - 28
    with pytest.raises(ValueError):
        om.observed[0, 0] = True


def test_large_map_region_is_large():
    grid = room_grid(438, 626, 0.05, boxes=[(100, 120, 200, 260), (300, 320, 100, 400)])
    pose = Pose2D(15.0, 11.0, 0.3)
    scan = cast_scan(grid, pose, n_beams=1080)
    reg = visible_region(scan, pose, grid=grid, range_m=30.0)
    assert reg.count > 150_000  # speed is measured by `mada bench`, not here


# robot poses (x, y, yaw) in the 6 x 4 m rooms of these tests
_POSES = st.tuples(st.floats(0.3, 5.6), st.floats(0.3, 3.6), st.floats(-math.pi, math.pi))


@settings(max_examples=25, deadline=None)
@given(poses=st.lists(_POSES, min_size=1, max_size=5), range_m=st.floats(0.5, 8.0))
def test_observed_never_decreases_and_visible_cells_are_free_within_range(poses, range_m):
    grid = room_grid(40, 60, 0.1, boxes=[(15, 25, 25, 30)])
    om = ObservedMap(grid, grid.free)
    x, y = centres(grid)
    prev = om.observed.copy()
    for px, py, yaw in poses:
        pose = Pose2D(px, py, yaw)
        if not grid.is_free_point(pose.xy):
            continue
        reg = visible_region(cast_scan(grid, pose, n_beams=360), pose, grid=grid, range_m=range_m)
        vis = reg.full()
        assert not (vis & ~grid.free).any()
        assert (np.hypot(x - px, y - py)[vis] <= range_m + 1e-5).all()
        before = om.observed_count
        n = om.update(reg)
        assert om.observed_count == before + n
        assert (om.observed >= prev).all()
        prev = om.observed.copy()


@settings(max_examples=30, deadline=None)
@given(
    poses=st.lists(_POSES, min_size=1, max_size=4),
    range_m=st.floats(0.5, 8.0),
    fov=st.sampled_from([2 * math.pi, 1.5 * math.pi, math.pi]),
    seed=st.integers(0, 2**31 - 1),
)
def test_cast_region_asked_cell_by_cell_equals_the_whole_box(poses, range_m, fov, seed):
    """`cast_region` evaluates only the cells asked about; each must get exactly the value of the
    whole-box `visible_region`, and the observed map must come out the same either way."""
    grid = room_grid(40, 60, 0.1, boxes=[(15, 25, 25, 30), (5, 8, 40, 52)])
    rng = np.random.default_rng(seed)
    target = grid.free & (rng.random(grid.shape) < 0.8)
    lazy_map, whole_map = ObservedMap(grid, target), ObservedMap(grid, target)
    for px, py, yaw in poses:
        pose = Pose2D(px, py, yaw)
        if not grid.is_free_point(pose.xy):
            continue
        people = [tuple(p) for p in rng.uniform((0.5, 0.5), (5.5, 3.5), (3, 2))]
        scan = cast_scan(grid, pose, n_beams=361, fov_rad=fov, discs_xy=people)
        whole = visible_region(scan, pose, grid=grid, range_m=range_m)
        lazy = cast_region(scan, pose, grid=grid, range_m=range_m)
        assert isinstance(lazy, CastRegion) and (lazy.rows, lazy.cols) == (whole.rows, whole.cols)
        # the observed map first, as the perception does: only the unobserved target is evaluated,
        # cell by cell when it is at most half the box
        asked = int(np.count_nonzero((lazy_map.target & ~lazy_map.observed)[lazy.rows, lazy.cols]))
        np.testing.assert_array_equal(lazy_map.update_cells(lazy), whole_map.update_cells(whole))
        assert (lazy._mask is None) == (asked <= 0.5 * whole.mask.size)
        if lazy._mask is None:  # an area's cells, evaluated alone
            rr, cc = np.nonzero(rng.random((9, 11)) < 0.6)
            cells = np.stack([rr + lazy.rows.start + 2, cc + lazy.cols.start], axis=1)
            assert lazy.count_cells_in([cells]).tolist() == whole.count_cells_in([cells]).tolist()
            assert lazy._mask is None
        h, w = whole.mask.shape
        r, c = rng.integers(0, h, 500), rng.integers(0, w, 500)
        np.testing.assert_array_equal(lazy.visible_at(r, c), whole.mask[r, c])
        cells = rng.integers(-3, (43, 63), (200, 2))
        np.testing.assert_array_equal(lazy.contains_cells(cells), whole.contains_cells(cells))
        rr, cc = np.nonzero(rng.random((12, 15)) < 0.5)
        cells = np.stack([rr + int(rng.integers(-5, 40)), cc + int(rng.integers(-5, 60))], axis=1)
        assert lazy.count_cells_in([cells]).tolist() == whole.count_cells_in([cells]).tolist()
        np.testing.assert_array_equal(lazy.mask, whole.mask)
    np.testing.assert_array_equal(lazy_map.observed, whole_map.observed)
    np.testing.assert_array_equal(lazy_map.remaining, whole_map.remaining)
    assert lazy_map.observed_count == whole_map.observed_count


@settings(max_examples=25, deadline=None)
@given(pose=_POSES, range_m=st.floats(0.5, 8.0), seed=st.integers(0, 2**31 - 1), lazy_first=st.booleans())
def test_count_cells_in_counts_the_visible_cells_of_each_group(pose, range_m, seed, lazy_first):
    """The dynamic areas' batched visibility count: each group's count is the number of its cells set
    in the whole-map mask, for a stored region and a region evaluated on demand, groups in and out of
    the bounding box and the map."""
    grid = room_grid(40, 60, 0.1, boxes=[(15, 25, 25, 30)])
    px, py, yaw = pose
    if not grid.is_free_point((px, py)):
        return
    rng = np.random.default_rng(seed)
    scan = cast_scan(grid, Pose2D(px, py, yaw), n_beams=361)
    whole = visible_region(scan, Pose2D(px, py, yaw), grid=grid, range_m=range_m)
    lazy = cast_region(scan, Pose2D(px, py, yaw), grid=grid, range_m=range_m)
    if not lazy_first:
        _ = lazy.mask  # stored before the count
    full = whole.full()
    groups, want = [], []
    for _ in range(int(rng.integers(0, 6))):
        h, w = int(rng.integers(1, 12)), int(rng.integers(1, 12))
        r0, c0 = int(rng.integers(-4, 40)), int(rng.integers(-4, 60))
        rr, cc = np.nonzero(rng.random((h, w)) < 0.6)
        rr, cc = rr + r0, cc + c0
        groups.append(np.stack([rr, cc], axis=1))
        on_map = (rr >= 0) & (rr < full.shape[0]) & (cc >= 0) & (cc < full.shape[1])
        want.append(int(full[rr[on_map], cc[on_map]].sum()))
    for reg in (whole, lazy):
        got = reg.count_cells_in(groups)
        assert got.dtype == np.int64 and got.shape == (len(groups),)
        assert got.tolist() == want
