"""Velocity map F of eq. (6) (paper Sec. 7.2.2)."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from common.errors import ConfigError
from common.grid import GridMap
from common.planning.velocity_map import StaticSpeeds, VelocityMapConfig, static_speed, velocity_map

RES = 0.1


def make_plan(free: np.ndarray, *, radius_m: float = 0.15, res: float = RES, yaw: float = 0.0,
              origin=(0.0, 0.0)) -> types.SimpleNamespace:
    grid = GridMap("t", free, ~free, res, origin_xy_m=origin, origin_yaw_rad=yaw)
    padded = np.pad(free, 1, constant_values=False)
    d_so = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * res
    d_so[~free] = 0.0
    return types.SimpleNamespace(grid=grid, d_so_m=d_so, cspace_free=free & (d_so >= radius_m))


def area(cells, n, dense):
    return types.SimpleNamespace(cells_rc=np.asarray(cells, dtype=np.int32).reshape(-1, 2), n_obstacles=n,
                                 dense=dense, density=0.0, area_id=0)


def block(r0, r1, c0, c1):
    rr, cc = np.mgrid[r0:r1, c0:c1]
    return np.stack([rr.ravel(), cc.ravel()], axis=1)


@pytest.fixture
def room():
    free = np.ones((12, 16), dtype=bool)
    free[6, 4] = False  # a pillar
    return make_plan(free)


def test_eq6_known_values(room):
    a = area(block(2, 4, 9, 12), 2, False)
    b = area(block(8, 10, 2, 4), 5, False)
    c = area(block(8, 10, 10, 13), 1, True)
    F = velocity_map(room, areas=(a, b, c), cfg=VelocityMapConfig())
    n_max = 5
    # free C-space: D_so + n_max + 1
    assert room.cspace_free[5, 12] and F[5, 12] == pytest.approx(room.d_so_m[5, 12] + n_max + 1)
    # non-dense: n_max - n_i + 1
    assert np.all(F[2:4, 9:12] == n_max - 2 + 1)
    assert np.all(F[8:10, 2:4] == n_max - 5 + 1)
    # dense: 0
    assert np.all(F[8:10, 10:13] == 0)
    # not C-space (border cells, the pillar and its 1-cell ring): 0
    assert np.all(F[~room.cspace_free] == 0)
    assert F[6, 4] == 0 and F[0, 8] == 0 and F[6, 5] == 0
    # free space is always faster than any area
    open_space = room.cspace_free.copy()
    for ar in (a, b, c):
        open_space[ar.cells_rc[:, 0], ar.cells_rc[:, 1]] = False
    assert np.all(F[open_space] > n_max + 1)


def test_obstacle_disc_is_zero(room):
    cfg = VelocityMapConfig(safety_factor=1.5, robot_radius_m=0.2)
    centre = np.array([[1.05, 0.55]])  # centre of cell (5, 10)
    F = velocity_map(room, obstacles_xy=centre, obstacle_radii_m=[0.1], cfg=cfg)
    radius = 0.1 + 1.5 * 0.2  # 0.4 m = 4 cells
    x, y = room.grid.cell_centres_xy()
    inside = np.hypot(x - 1.05, y - 0.55) <= radius + 1e-9
    assert inside.sum() > 30
    assert np.all(F[inside] == 0)
    outside = ~inside & room.cspace_free
    assert np.all(F[outside] > 0)
    assert F[5, 13] == 0 and F[3, 13] == 0  # 0.3 m and 0.36 m from the centre
    assert F[1, 13] > 0 and F[3, 5] > 0 and F[10, 10] > 0  # 0.5 m and more


def test_overlap_slower_wins(room):
    a = area(block(2, 6, 8, 12), 1, False)
    b = area(block(4, 8, 10, 14), 3, False)
    d = area(block(3, 5, 8, 10), 0, True)
    F = velocity_map(room, areas=(a, b, d))
    n_max = 3
    assert F[5, 11] == n_max - 3 + 1  # a and b overlap: b is slower
    assert F[2, 11] == n_max - 1 + 1
    assert F[3, 9] == 0  # dense wins over a


def test_no_areas_equals_static_speed_and_cache_is_safe(room):
    speeds = StaticSpeeds(room)  # a planner's own
    s1 = speeds.static()
    s2 = speeds.static()
    assert s1 is s2 and not s1.flags.writeable
    assert np.array_equal(s1, static_speed(room))
    assert np.allclose(s1[room.cspace_free], room.d_so_m[room.cspace_free] + 1)
    assert np.all(s1[~room.cspace_free] == 0)
    F = velocity_map(room, areas=(), obstacles_xy=[[0.75, 0.75]], obstacle_radii_m=[0.1], speeds=speeds)
    assert F.flags.writeable and F[7, 7] == 0
    assert s1[7, 7] > 0  # the cache was not written into
    F[:] = 0
    assert speeds.static().max() > 0


def test_area_cells_outside_grid_and_on_walls_are_ignored(room):
    cells = np.array([[-1, 3], [3, 99], [0, 0], [3, 3]])
    F = velocity_map(room, areas=(area(cells, 4, False),))
    assert F[0, 0] == 0  # a wall stays a wall
    assert F[3, 3] == 1.0  # n_max - n + 1 with n = n_max


def test_config_validation():
    with pytest.raises(ConfigError):
        VelocityMapConfig(safety_factor=-0.1)
    with pytest.raises(ConfigError):
        VelocityMapConfig(robot_radius_m=0.0)
    with pytest.raises(ConfigError):
        VelocityMapConfig(robot_radius_m=float("nan"))
    assert VelocityMapConfig(safety_factor=0.0).safety_factor == 0.0


@settings(max_examples=40, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    obstacles=st.lists(st.tuples(st.floats(0.0, 2.4), st.floats(0.0, 1.8), st.floats(0.05, 0.4)),
                       max_size=4),
    n_obs=st.lists(st.tuples(st.integers(0, 8), st.booleans(), st.integers(0, 9), st.integers(0, 13)),
                   max_size=4),
    safety=st.floats(0.0, 2.0),
)
def test_properties(yaw, obstacles, n_obs, safety):
    free = np.ones((20, 25), dtype=bool)
    free[:, 12] = False
    free[8:11, 12] = True
    plan = make_plan(free, yaw=yaw, origin=(0.3, -0.2))
    areas = tuple(area(block(r, r + 5, c, c + 6), n, dense) for n, dense, r, c in n_obs)
    cfg = VelocityMapConfig(safety_factor=safety, robot_radius_m=0.2)
    # obstacle positions in the grid frame -> world
    pts_g = np.array([[x / RES, y / RES] for x, y, _ in obstacles]).reshape(-1, 2)
    pts = plan.grid.world_from_grid(pts_g)
    radii = np.array([r for _, _, r in obstacles])
    F = velocity_map(plan, areas=areas, obstacles_xy=pts, obstacle_radii_m=radii, cfg=cfg)
    assert F.shape == free.shape and np.all(F >= 0) and np.all(np.isfinite(F))
    assert np.all(F[~plan.cspace_free] == 0)
    x, y = plan.grid.cell_centres_xy()
    in_disc = np.zeros(free.shape, dtype=bool)
    for (px, py), r in zip(pts, radii, strict=True):
        in_disc |= np.hypot(x - px, y - py) <= r + safety * 0.2 - 1e-9
    assert np.all(F[in_disc] == 0)
    centre_rc = plan.grid.cells_from_points(pts)
    centre_rc = centre_rc[plan.grid.contains_cells(centre_rc)]
    assert np.all(F[centre_rc[:, 0], centre_rc[:, 1]] == 0)  # the cell holding an obstacle is always 0
    in_disc[centre_rc[:, 0], centre_rc[:, 1]] = True
    near = np.zeros(free.shape, dtype=bool)  # disc edge: allow round-off either way
    for (px, py), r in zip(pts, radii, strict=True):
        near |= np.abs(np.hypot(x - px, y - py) - (r + safety * 0.2)) < 1e-6
    in_disc |= near
    assert np.all(F[in_disc] == 0)
    in_area = np.zeros(free.shape, dtype=bool)
    for a in areas:
        in_area[a.cells_rc[:, 0], a.cells_rc[:, 1]] = True
    n_max = max((a.n_obstacles for a in areas), default=0)
    open_free = plan.cspace_free & ~in_area & ~in_disc
    assert np.allclose(F[open_free], plan.d_so_m[open_free] + n_max + 1)
    area_vals = F[in_area & plan.cspace_free & ~in_disc]
    if area_vals.size:
        assert area_vals.max() <= n_max + 1
        if open_free.any():
            assert F[open_free].min() > area_vals.max()
    for a in areas:
        if a.dense:
            assert np.all(F[a.cells_rc[:, 0], a.cells_rc[:, 1]] == 0)
