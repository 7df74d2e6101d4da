"""FMM travel time and gradient-descent paths of the low-level planner (paper Sec. 7.2.2, Fig. 14)."""

from __future__ import annotations

import types

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from common.errors import GoalUnreachable, PlanningError, StartOccupied
from common.grid import GridMap
from common.planning.fmm import descend_path, plan_path, travel_time
from common.planning.velocity_map import velocity_map

RES = 0.1


def make_plan(free: np.ndarray, *, radius_m: float = 0.15, res: float = RES) -> types.SimpleNamespace:
    grid = GridMap("t", free, ~free, res)
    padded = np.pad(free, 1, constant_values=False)
    d_so = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * res
    d_so[~free] = 0.0
    return types.SimpleNamespace(grid=grid, d_so_m=d_so, cspace_free=free & (d_so >= radius_m))


def area(cells, n, dense):
    return types.SimpleNamespace(cells_rc=np.asarray(cells).reshape(-1, 2), n_obstacles=n, dense=dense)


def block(r0, r1, c0, c1):
    rr, cc = np.mgrid[r0:r1, c0:c1]
    return np.stack([rr.ravel(), cc.ravel()], axis=1)


def centre(grid, r, c):
    return grid.points_from_cells(np.array([[r, c]]))[0]


def cells_of(grid, pts):
    return grid.cells_from_points(pts)


# -- travel time ------------------------------------------------------------------------------------

def test_travel_time_known_answers():
    F = np.ones((9, 11))
    F[:, 7] = 0.0  # a wall cuts columns 8..10 off
    T = travel_time(F, (4, 3), resolution_m=0.5)
    assert isinstance(T, np.ma.MaskedArray)
    assert T.mask[:, 7].all() and T.mask[:, 8:].all()  # zero speed and unreachable: masked
    assert not T.mask[:, :7].any()
    assert np.unravel_index(np.argmin(T), T.shape) == (4, 3)
    # uniform speed 1, dx 0.5: T ~ distance in metres (to the source cell's edge)
    assert T[4, 6] == pytest.approx(3 * 0.5 - 0.25, abs=0.05)
    assert T[4, 0] == pytest.approx(T[4, 6], abs=1e-9)
    # twice the speed, half the time
    T2 = travel_time(np.where(F > 0, 2.0, 0.0), (4, 3), resolution_m=0.5)
    assert np.allclose(T2[:, :7], T[:, :7] / 2, rtol=1e-6)


def test_travel_time_narrow_band_and_bad_source():
    F = np.ones((30, 30))
    full = travel_time(F, (15, 15), resolution_m=0.1)
    band = travel_time(F, (15, 15), resolution_m=0.1, narrow=0.5)
    assert band.count() < full.count()
    assert band.mask[15, 29] and not band.mask[15, 17]
    assert band[15, 17] == pytest.approx(full[15, 17])
    F[3, 3] = 0.0
    with pytest.raises(GoalUnreachable):
        travel_time(F, (3, 3), resolution_m=0.1)
    with pytest.raises(GoalUnreachable):
        travel_time(F, (40, 3), resolution_m=0.1)


# -- descent -----------------------------------------------------------------------------------------

def test_open_room_path_is_straight_and_dense():
    free = np.ones((30, 40), dtype=bool)
    plan = make_plan(free)
    F = np.where(plan.cspace_free, 1.0, 0.0)  # uniform speed: the path is a straight line
    start, goal = centre(plan.grid, 5, 5), centre(plan.grid, 22, 33)
    p = plan_path(F, grid=plan.grid, goal_xy=goal, start_xy=start)
    pts = p.points_xy
    assert np.allclose(pts[0], start) and np.allclose(pts[-1], goal)
    d = goal - start
    lateral = np.abs((pts[:, 0] - start[0]) * d[1] - (pts[:, 1] - start[1]) * d[0]) / np.hypot(*d)
    assert lateral.max() < 0.6 * RES
    steps = np.hypot(*np.diff(pts, axis=0).T)
    assert steps.max() <= 1.05 * RES
    assert pts.shape[0] == pytest.approx(np.hypot(*d) / RES, abs=3)
    assert p.cost_s == pytest.approx(np.hypot(*d), rel=0.05)


@st.composite
def obstacle_worlds(draw):
    h, w = 24, 30
    free = np.ones((h, w), dtype=bool)
    for _ in range(draw(st.integers(0, 6))):
        r, c = draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1))
        free[r:r + draw(st.integers(1, 10)), c:c + draw(st.integers(1, 10))] = False
    seed = draw(st.integers(0, 2**31 - 1))
    return free, seed


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(obstacle_worlds())
def test_path_never_enters_zero_speed_and_ends_at_goal(world):
    free, seed = world
    plan = make_plan(free)
    F = velocity_map(plan)
    labels, n = ndimage.label(F > 0)  # 4-connected, as the FMM stencil
    assume(n > 0)
    sizes = np.bincount(labels.ravel())[1:]
    big = int(np.argmax(sizes)) + 1
    assume(sizes[big - 1] >= 2)
    rng = np.random.default_rng(seed)
    cells = np.argwhere(labels == big)
    s_rc, g_rc = cells[rng.choice(len(cells), 2, replace=False)]
    jitter = rng.uniform(-0.45, 0.45, size=2) * RES
    start = centre(plan.grid, *s_rc) + jitter
    goal = centre(plan.grid, *g_rc)
    p = plan_path(F, grid=plan.grid, goal_xy=goal, start_xy=start)
    pts = p.points_xy
    assert np.allclose(pts[0], start) and np.allclose(pts[-1], goal)
    rc = cells_of(plan.grid, pts)
    assert np.all(F[rc[:, 0], rc[:, 1]] > 0)
    # denser check: points between samples too
    mid = 0.5 * (pts[1:] + pts[:-1])
    rc = cells_of(plan.grid, mid)
    assert np.all(F[rc[:, 0], rc[:, 1]] > 0)
    assert np.hypot(*np.diff(pts, axis=0).T).max() <= 1.5 * RES
    assert p.cost_s >= 0


def two_way_map():
    """A room split by a wall (column 20): a short gap (rows 10..17) and a long way round (rows 34..41)."""
    free = np.ones((44, 41), dtype=bool)
    free[:, 20] = False
    free[10:18, 20] = True
    free[34:42, 20] = True
    return free


def test_path_goes_around_a_dense_area():
    plan = make_plan(two_way_map())
    start, goal = centre(plan.grid, 13, 5), centre(plan.grid, 13, 35)
    F0 = velocity_map(plan)
    direct = plan_path(F0, grid=plan.grid, goal_xy=goal, start_xy=start).points_xy
    assert cells_of(plan.grid, direct)[:, 0].max() < 25  # through the short gap
    dense = area(block(6, 22, 16, 25), 4, True)
    F = velocity_map(plan, areas=(dense,))
    p = plan_path(F, grid=plan.grid, goal_xy=goal, start_xy=start).points_xy
    rc = cells_of(plan.grid, p)
    in_dense = (rc[:, 0] >= 6) & (rc[:, 0] < 22) & (rc[:, 1] >= 16) & (rc[:, 1] < 25)
    assert not in_dense.any()
    assert rc[:, 0].max() >= 34  # it went round through the long way
    assert np.allclose(p[-1], goal)


def test_path_crosses_a_non_dense_area_when_it_is_the_only_way():
    free = two_way_map()
    free[34:42, 20] = False  # close the long way
    plan = make_plan(free)
    start, goal = centre(plan.grid, 13, 5), centre(plan.grid, 13, 35)
    crowd = area(block(6, 22, 16, 25), 4, False)
    other = area(block(30, 40, 2, 10), 9, False)  # n_max = 9 -> the crowd's speed is 6
    F = velocity_map(plan, areas=(crowd, other))
    p = plan_path(F, grid=plan.grid, goal_xy=goal, start_xy=start).points_xy
    rc = cells_of(plan.grid, p)
    assert np.any((rc[:, 1] >= 16) & (rc[:, 1] < 25) & (rc[:, 0] >= 6) & (rc[:, 0] < 22))
    assert np.allclose(p[-1], goal)
    dense = area(block(6, 22, 16, 25), 4, True)
    with pytest.raises(GoalUnreachable):
        plan_path(velocity_map(plan, areas=(dense,)), grid=plan.grid, goal_xy=goal, start_xy=start)


def test_path_keeps_to_the_corridor_centre():
    free = np.zeros((24, 80), dtype=bool)
    free[4:20, :] = True  # rows 4..19: 1.6 m wide, centre line y = 1.2 m
    free[:, 0] = free[:, -1] = False
    plan = make_plan(free)
    start = np.array([0.5, 0.9])  # 0.3 m off the centre line
    goal = np.array([7.5, 1.5])
    p = plan_path(velocity_map(plan), grid=plan.grid, goal_xy=goal, start_xy=start).points_xy
    middle = p[(p[:, 0] > 2.0) & (p[:, 0] < 6.0)]
    assert middle.shape[0] > 30
    assert np.abs(middle[:, 1] - 1.2).max() < 0.08
    # uniform speed would hug a straight line from start to goal instead
    straight = plan_path(np.where(plan.cspace_free, 1.0, 0.0), grid=plan.grid, goal_xy=goal,
                         start_xy=start).points_xy
    m2 = straight[(straight[:, 0] > 2.0) & (straight[:, 0] < 3.0)]
    assert np.abs(m2[:, 1] - 1.2).max() > 0.1


def test_start_inside_an_obstacle_disc():
    free = np.ones((30, 30), dtype=bool)
    plan = make_plan(free)
    start = centre(plan.grid, 10, 10)
    goal = centre(plan.grid, 25, 25)
    F = velocity_map(plan, obstacles_xy=(start + np.array([0.2, 0.0]))[None], obstacle_radii_m=[0.2])
    r, c = cells_of(plan.grid, start[None])[0]
    assert F[r, c] == 0
    p = plan_path(F, grid=plan.grid, goal_xy=goal, start_xy=start).points_xy
    assert np.allclose(p[0], start) and np.allclose(p[-1], goal)
    rc = cells_of(plan.grid, p)
    first_ok = int(np.argmax(F[rc[:, 0], rc[:, 1]] > 0))
    assert np.hypot(*(p[first_ok] - start)) <= 1.0 + RES
    assert np.all(F[rc[first_ok:, 0], rc[first_ok:, 1]] > 0)


def test_start_errors():
    free = np.ones((40, 40), dtype=bool)
    free[:, 20] = False  # two halves
    plan = make_plan(free)
    F = velocity_map(plan)
    goal = centre(plan.grid, 20, 30)
    with pytest.raises(GoalUnreachable):  # the start is fine but in the other half
        plan_path(F, grid=plan.grid, goal_xy=goal, start_xy=centre(plan.grid, 20, 5))
    F2 = F.copy()
    F2[5:35, 0:15] = 0.0  # a wide zero-speed zone around the start
    with pytest.raises(StartOccupied):
        plan_path(F2, grid=plan.grid, goal_xy=centre(plan.grid, 20, 17), start_xy=centre(plan.grid, 20, 3))
    with pytest.raises(StartOccupied):
        plan_path(F, grid=plan.grid, goal_xy=goal, start_xy=np.array([-5.0, -5.0]))
    T = travel_time(F, (20, 30), resolution_m=RES)
    with pytest.raises(PlanningError):
        descend_path(T, centre(plan.grid, 20, 25), grid=plan.grid, step_cells=2.0)


def test_descend_path_plain_api_and_rotated_grid():
    free = np.ones((20, 30), dtype=bool)
    grid = GridMap("r", free, ~free, 0.1, origin_xy_m=(1.0, 2.0), origin_yaw_rad=0.7)
    F = np.ones(free.shape)
    T = travel_time(F, (15, 25), resolution_m=0.1)
    start = grid.points_from_cells(np.array([[3, 3]]))[0]
    pts = descend_path(T, start, grid=grid)
    assert np.allclose(pts[0], start)
    end_rc = grid.cells_from_points(pts[-1:])[0]
    assert tuple(end_rc) == (15, 25)
    tv = np.array([T[r, c] for r, c in grid.cells_from_points(pts)])
    assert np.all(np.diff(tv) <= 1e-9)  # T never increases along the path (cell-wise)


def test_a_goal_walled_in_by_zero_speed_cells_is_unreachable_not_a_crash():
    # a passable goal cell whose four neighbours are impassable (a person's inflated disc all round
    # it): scikit-fmm finds no front to march ("no zero contour"); the planner must hear "unreachable"
    speed = np.ones((20, 20))
    speed[8:13, 8:13] = 0.0
    speed[10, 10] = 1.0  # the goal, alone inside the ring
    with pytest.raises(GoalUnreachable):
        travel_time(speed, (10, 10), resolution_m=0.05)
