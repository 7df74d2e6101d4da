"""High-level planner (Sec. 7.1, eq. 2-5, Alg. 2, Sec. 8.1.3) on hand-built stand-in plans."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import skfmm
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra

from common.errors import ConfigError
from common.grid import GridMap
from common.planning.goal_geometry import travel_time_at as _travel_time
from common.planning.goals import GoalDecision, HighLevelConfig
from common.planning.high_level import HighLevelPlanner
from common.planning.partition_tree import monitoring_cost
from common.planning.standpoints import StandpointConfig

RES = 0.1
# standpoints searched within 5 cm only: no pose nearer than x_p can stand in for it (Alg. 2 line 2 as
# printed); the stand-in itself is tested on its own
XP_ONLY = StandpointConfig(standpoint_range_m=0.05)


def make_plan(free, labels, points_rc, *, radius_cells=1.0, d_min=None, d_max=None, edges=None):
    """A stand-in OfflinePlan: C-space = free cells at least ``radius_cells`` from a blocked cell."""
    free = np.asarray(free, bool)
    grid = GridMap("t", free=free, occupied=~free, resolution_m=RES)
    d_so = ndimage.distance_transform_edt(np.pad(free, 1))[1:-1, 1:-1] * RES
    cspace = free & (d_so >= radius_cells * RES)
    _, ind = ndimage.distance_transform_edt(~cspace, return_indices=True)
    nearest = np.stack([ind[0], ind[1]], axis=-1)
    labels = np.where(free, labels, -1).astype(np.int32)
    pts = np.asarray(points_rc, dtype=np.int64)
    n = pts.shape[0]
    counts = np.bincount(labels[labels >= 0], minlength=n)
    rr, cc = np.nonzero(labels >= 0)
    lab = labels[rr, cc]
    dist = np.hypot(rr - pts[lab, 0], cc - pts[lab, 1]) * RES
    if d_max is None:
        d_max = np.asarray(ndimage.maximum(dist, lab, np.arange(n)))
    if d_min is None:
        d_min = np.asarray(d_max) / 2
    if edges is None:
        a = np.concatenate([labels[:, :-1].ravel(), labels[:-1, :].ravel()])
        b = np.concatenate([labels[:, 1:].ravel(), labels[1:, :].ravel()])
        k = (a >= 0) & (b >= 0) & (a != b)
        edges = np.unique(np.stack([np.minimum(a[k], b[k]), np.maximum(a[k], b[k])], 1), axis=0)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    xy = grid.points_from_cells(pts)
    d_ij = np.hypot(*(xy[edges[:, 0]] - xy[edges[:, 1]]).T)
    neighbours = tuple(
        tuple(sorted({int(j) for e in edges for j in e if i in e and j != i})) for i in range(n)
    )
    parts = SimpleNamespace(
        labels=labels,
        points_rc=pts,
        points_xy=xy,
        v_p_m=d_so[pts[:, 0], pts[:, 1]],
        cell_counts=counts,
        d_min_m=np.asarray(d_min, float),
        d_max_m=np.asarray(d_max, float),
    )
    graph = SimpleNamespace(edges=edges, d_ij_m=d_ij, neighbours=neighbours)
    return SimpleNamespace(
        grid=grid, d_so_m=d_so, cspace_free=cspace, nearest_cspace_rc=nearest, partitions=parts, graph=graph
    )


def strips(h=12, w=41, n=4):
    """A walled rectangle cut into ``n`` vertical strips (partitions 0..n-1, a chain in G_P)."""
    free = np.zeros((h, w), bool)
    free[1:-1, 1:-1] = True
    width = (w - 2) // n
    labels = np.clip((np.arange(w) - 1) // width, 0, n - 1)[None, :].repeat(h, 0)
    pts = [(h // 2, 1 + width * i + width // 2) for i in range(n)]
    return free, labels, pts


def xy_of(plan, rc):
    return tuple(plan.grid.points_from_cells(np.array([rc]))[0])


def speed_of(plan):
    return np.where(plan.grid.free, 1.0 + plan.d_so_m, 0.0)


def full_dr(plan, speed, robot_rc):
    phi = np.ones(speed.shape)
    phi[robot_rc] = 0
    T = skfmm.travel_time(np.ma.MaskedArray(phi, speed <= 0), speed, dx=RES)
    return np.ma.filled(T.astype(float), np.inf)


# -- config and eq. (4) ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw",
    [
        dict(visibility_range_m=0.0),
        dict(visibility_range_m=-1),
        dict(visibility_range_m=2, v_max_mps=0),
        dict(visibility_range_m=2, min_group_m2=-1.0),
        dict(visibility_range_m=2, cut_off_groups=0),
        dict(visibility_range_m=2, wait_scale=-1),
        dict(visibility_range_m=2, goal_tolerance_m=float("nan")),
        dict(visibility_range_m=2, settle_s=float("nan")),
    ],
)
def test_config_rejects_bad_values(kw):
    with pytest.raises(ConfigError):
        HighLevelConfig(**kw)


def test_monitoring_cost_eq4_known_values():
    c = monitoring_cost(
        visibility_range_m=2.0,
        v_max_mps=0.5,
        unseen_cells=np.array([10, 50, 50, 0]),
        total_cells=np.array([100, 100, 100, 100]),
        d_min_m=np.array([1.0, 3.0, 1.0, 3.0]),
        d_max_m=np.array([1.5, 4.0, 3.0, 4.0]),
    )
    # seen from x_p -> 1; (2 / 0.5) * 0.5 * (3*4/4 - 1) = 4; printed value negative -> clamp 1;
    # nothing unseen -> 0
    np.testing.assert_allclose(c, [1.0, 4.0, 1.0, 0.0])


# -- tree, branch and partition selection -----------------------------------------------------
def test_tree_is_dijkstra_tree_and_branch_follows_it():
    # 2x2 quadrants, no diagonal edges; x_p of 1 placed so that 0 -> 1 -> 3 is shorter than 0 -> 2 -> 3
    h = w = 22
    free = np.zeros((h, w), bool)
    free[1:-1, 1:-1] = True
    rr, cc = np.mgrid[0:h, 0:w]
    labels = (rr >= 11).astype(int) * 2 + (cc >= 11)
    pts = [(5, 5), (8, 13), (16, 5), (16, 16)]
    plan = make_plan(free, labels, pts)
    remaining = plan.partitions.labels == 3
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0))
    dec = hl.plan_goal(robot_xy=xy_of(plan, (5, 5)), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    xy = plan.partitions.points_xy
    m = np.zeros((4, 4))
    for (i, j), d in zip(plan.graph.edges, plan.graph.d_ij_m, strict=True):
        m[i, j] = m[j, i] = d / 0.5
    _, pred = dijkstra(m, indices=0, return_predecessors=True)
    assert pred[3] == 1
    assert dec.reason == "new" and dec.branch == (0, 1, 3) and dec.partition == 3
    ct = (np.linalg.norm(xy[1] - xy[0]) + np.linalg.norm(xy[3] - xy[1])) / 0.5
    assert dec.branch_costs[3] == pytest.approx(ct + 1.0)  # r_v >= d_max: c_m = 1
    assert np.isinf(dec.branch_costs[[0, 1, 2]]).all()


def test_cheapest_branch_and_first_partition_with_remaining():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    remaining = (lab == 2) | (lab == 3)
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0), XP_ONLY)
    dec = hl.plan_goal(robot_xy=xy_of(plan, pts[0]), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    costs = dec.branch_costs
    assert np.isinf(costs[[0, 1]]).all()  # no remaining cells: not candidate branch ends
    xy = plan.partitions.points_xy
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1) / 0.5
    np.testing.assert_allclose(costs[2:], [step[0] + step[1] + 1, step.sum() + 2])
    assert dec.branch == (0, 1, 2) and dec.partition == 2
    assert dec.goal_kind == "x_p" and dec.goal_rc == tuple(pts[2])


def test_dense_area_prunes_partition_behind_it():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    remaining = (lab == 0) | (lab == 3)
    speed = speed_of(plan)
    speed[:, 8:12] = 0.0  # a dense dynamic area across the whole height between 0 and 1
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0))
    dec = hl.plan_goal(robot_xy=xy_of(plan, pts[1]), remaining=remaining, speed=speed, now_s=0.0)
    assert dec.partition == 3 and dec.branch == (1, 2, 3)
    assert np.isinf(dec.branch_costs[0])
    n_behind = int((remaining & (np.arange(41)[None, :] < 8)).sum())
    n_in_area = int((remaining & (np.arange(41)[None, :] >= 8) & (lab == 0)).sum())
    assert dec.blocked_cells == n_behind + n_in_area > 0
    # everything left lies in or behind the area: a reachable pose that sees some of it
    dec2 = hl.plan_goal(
        robot_xy=xy_of(plan, pts[1]), remaining=remaining & (lab == 0), speed=speed, now_s=1.0
    )
    assert dec2.reason == "new" and dec2.goal_kind == "group" and dec2.goal_rc[1] >= 12
    # seen from nowhere the robot can reach now (r_v of 0.2 m): none_reachable, nothing discarded
    hl2 = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=0.2))
    dec3 = hl2.plan_goal(
        robot_xy=xy_of(plan, pts[1]), remaining=remaining & (lab == 0), speed=speed, now_s=1.0
    )
    assert dec3.reason == "none_reachable" and dec3.goal_xy is None and dec3.blocked_cells > 0
    assert dec3.discard_mask is None


def test_complete_when_nothing_remains():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0))
    dec = hl.plan_goal(
        robot_xy=xy_of(plan, pts[0]), remaining=np.zeros(free.shape, bool), speed=speed_of(plan), now_s=0.0
    )
    assert isinstance(dec, GoalDecision)
    assert dec.reason == "complete" and dec.goal_xy is None and dec.blocked_cells == 0


# -- Alg. 2 -------------------------------------------------------------------------------------
def open_room(h=20, w=30):
    free = np.zeros((h, w), bool)
    free[1:-1, 1:-1] = True
    return make_plan(free, np.zeros((h, w), int), [(h // 2, w // 2)])


# the stopping disc of a standpoint at 0.1 m cells: StandpointConfig.stop_radius_m = 0.25 m is 2.5
# cells, the 8 compass points rounded to whole cells
STOP_RIM = [(0, 2), (2, 2), (2, 0), (2, -2), (0, -2), (-2, -2), (-2, 0), (-2, 2)]


def disc_within(plan, rr, cc, grp, r_cells):
    """bool [N, G]: in an open room, does C-space cell (rr, cc) see group cell g from its whole
    stopping disc -- is g within ``r_cells`` of the cell and of each C-space cell of the rim."""
    h, w = plan.cspace_free.shape
    out = np.hypot(rr[:, None] - grp[:, 0], cc[:, None] - grp[:, 1]) <= r_cells
    for dr, dc in STOP_RIM:
        r2, c2 = rr + dr, cc + dc
        inside = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        stop = np.zeros(rr.shape, bool)
        stop[inside] = plan.cspace_free[r2[inside], c2[inside]]
        out &= (np.hypot(r2[:, None] - grp[:, 0], c2[:, None] - grp[:, 1]) <= r_cells) | ~stop[:, None]
    return out


def expected_standpoint(plan, grp, robot, r_v_cells):
    """In a room where nothing occludes, a C-space cell sees a cell within r_v of it and of each
    C-space cell of its stopping disc: the standpoint is the cell of minimum D_r among those that see
    at least half as many group cells as the best one."""
    rr, cc = np.nonzero(plan.cspace_free)
    sees = disc_within(plan, rr, cc, grp, r_v_cells).sum(axis=1)
    ok = 2 * sees >= sees.max()
    dr = full_dr(plan, speed_of(plan), robot)
    best = np.argmin(np.where(ok, dr[rr, cc], np.inf))
    return (int(rr[best]), int(cc[best]))


def test_alg2_smallest_group_nearest_seeing_standpoint_and_noise_discard():
    plan = open_room()
    remaining = np.zeros(plan.grid.shape, bool)
    remaining[4, 5:15] = True  # group of 10
    remaining[12:14, 20:23] = True  # group of 6: the smallest real group
    remaining[16, 3:5] = True  # group of 2: noise (below 0.04 m^2 = 4 cells of 0.1 m)
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=1.0))  # r_v < d_max: groups
    robot = (3, 27)
    dec = hl.plan_goal(robot_xy=xy_of(plan, robot), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    assert dec.reason == "new" and dec.goal_kind == "group"
    noise = np.zeros_like(remaining)
    noise[16, 3:5] = True
    np.testing.assert_array_equal(dec.discard_mask, noise)
    assert hl.discarded_cells["noise"] == 2
    # Known answer: nothing occludes in the open room, so a C-space cell sees a group cell when the
    # two are within r_v = 10 cells; the standpoint is the cell of minimum D_r among those seeing at
    # least half as many of the 6 cells as the best cell does (all 6)
    grp = np.argwhere(remaining[12:14, 20:23]) + np.array([12, 20])
    assert dec.goal_rc == expected_standpoint(plan, grp, robot, 10.0)
    assert np.hypot(*(np.array(dec.goal_rc) - grp).T).min() <= 10.0


def test_alg2_xp_when_visibility_covers_partition():
    plan = open_room()
    remaining = np.zeros(plan.grid.shape, bool)
    remaining[3:6, 3:6] = True
    d_max = float(plan.partitions.d_max_m[0])
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=d_max + 0.01), XP_ONLY)
    dec = hl.plan_goal(robot_xy=xy_of(plan, (15, 25)), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    assert dec.goal_kind == "x_p" and dec.goal_rc == (10, 15)
    hl2 = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=d_max - 0.01))
    dec2 = hl2.plan_goal(robot_xy=xy_of(plan, (15, 25)), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    assert dec2.goal_kind == "group"
    assert dec2.goal_rc == expected_standpoint(plan, np.argwhere(remaining), (15, 25), (d_max - 0.01) / RES)


# -- stickiness and eq. (5) ---------------------------------------------------------------------
def test_goal_is_kept_across_calls_until_forced():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    remaining = (lab == 0) | (lab == 3)
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0))
    sp = speed_of(plan)
    d1 = hl.plan_goal(robot_xy=xy_of(plan, (6, 14)), remaining=remaining, speed=sp, now_s=0.0)
    assert d1.reason == "new" and d1.partition == 0
    # the robot now stands next to partition 3, which would be the cheaper choice from here
    d2 = hl.plan_goal(robot_xy=xy_of(plan, (6, 30)), remaining=remaining, speed=sp, now_s=1.0)
    assert d2.reason == "kept" and d2.goal_rc == d1.goal_rc
    d3 = hl.plan_goal(robot_xy=xy_of(plan, (6, 30)), remaining=remaining, speed=sp, now_s=2.0, force=True)
    assert d3.reason == "new" and d3.partition == 3
    # target seen -> a new goal
    d4 = hl.plan_goal(robot_xy=xy_of(plan, (6, 30)), remaining=remaining & (lab == 0), speed=sp, now_s=3.0)
    assert d4.reason == "new" and d4.partition == 0


def test_wait_eq5_then_discard():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    remaining = np.zeros(free.shape, bool)
    remaining[3:5, 12:15] = True  # occluded by a person, statically visible from x_p of partition 1
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0))
    sp = speed_of(plan)
    person = dict(occluders_xy=np.array([xy_of(plan, (5, 13))]), occluder_radii_m=np.array([0.3]))
    d1 = hl.plan_goal(robot_xy=xy_of(plan, pts[0]), remaining=remaining, speed=sp, now_s=0.0, **person)
    assert d1.partition == 1 and d1.goal_kind == "x_p"
    t_wait = 2.0 * plan.partitions.d_max_m[1] / 0.5
    at = d1.goal_xy
    d2 = hl.plan_goal(robot_xy=at, remaining=remaining, speed=sp, now_s=10.0, **person)
    assert d2.reason == "waiting" and d2.t_wait_s == pytest.approx(t_wait) and d2.goal_rc == d1.goal_rc
    d3 = hl.plan_goal(robot_xy=at, remaining=remaining, speed=sp, now_s=10.0 + 0.5 * t_wait, **person)
    assert d3.reason == "waiting" and d3.discard_mask is None
    remaining2 = remaining | (lab == 3)
    d4 = hl.plan_goal(robot_xy=at, remaining=remaining2, speed=sp, now_s=10.0 + t_wait + 0.01, **person)
    np.testing.assert_array_equal(d4.discard_mask, remaining)
    assert d4.reason == "new" and d4.partition == 3
    assert hl.discarded_cells["waited"] == int(remaining.sum())
    d5 = hl.plan_goal(robot_xy=at, remaining=remaining, speed=sp, now_s=10.0 + t_wait + 0.01, force=True)
    assert d5.reason != "waiting"


def test_wait_ends_once_settled_when_nobody_hides_the_cells():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    remaining = np.zeros(free.shape, bool)
    remaining[3:5, 12:15] = True  # in plain view of x_p of partition 1, nobody in between
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0, settle_s=1.0))
    sp = speed_of(plan)
    d1 = hl.plan_goal(robot_xy=xy_of(plan, pts[0]), remaining=remaining, speed=sp, now_s=0.0)
    at = d1.goal_xy
    assert hl.plan_goal(robot_xy=at, remaining=remaining, speed=sp, now_s=10.0).reason == "waiting"
    assert hl.plan_goal(robot_xy=at, remaining=remaining, speed=sp, now_s=10.5).reason == "waiting"
    d3 = hl.plan_goal(robot_xy=at, remaining=remaining, speed=sp, now_s=11.0)
    np.testing.assert_array_equal(d3.discard_mask, remaining)
    assert d3.reason == "complete" and hl.discarded_cells["unrevealed"] == int(remaining.sum())


def test_x_p_that_sees_none_falls_through_to_a_standpoint_that_sees_them():
    plan = open_room()
    free = plan.grid.free.copy()
    free[2:11, 8] = False  # a wall hides cells (4..6, 3..5) from x_p (10, 15)
    plan = make_plan(free, np.zeros(free.shape, int), [(10, 15)])
    remaining = np.zeros(free.shape, bool)
    remaining[4:7, 3:6] = True
    d_max = float(plan.partitions.d_max_m[0])
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=d_max + 0.01))
    dec = hl.plan_goal(robot_xy=xy_of(plan, (15, 25)), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    assert dec.goal_kind == "group"  # x_p cannot see them: Alg. 2 falls through to the groups
    assert hl.tried_mask[10, 15]
    r, c = dec.goal_rc
    assert c < 8 or r >= 11  # on the cells' side of the wall, or past its end: where they are in view


def test_eq5_at_x_p_discards_what_x_p_cannot_see():
    plan = open_room()
    free = plan.grid.free.copy()
    free[2:9, 8] = False  # a wall hides cells (3..5, 3..5) from x_p (10, 15); (10..12, 3..5) stay in view
    plan = make_plan(free, np.zeros(free.shape, int), [(10, 15)])
    remaining = np.zeros(free.shape, bool)
    remaining[3:6, 3:6] = True
    remaining[10:13, 3:6] = True
    d_max = float(plan.partitions.d_max_m[0])
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=d_max + 0.01), XP_ONLY)
    sp = speed_of(plan)
    d1 = hl.plan_goal(robot_xy=xy_of(plan, (15, 25)), remaining=remaining, speed=sp, now_s=0.0)
    assert d1.goal_kind == "x_p" and d1.goal_rc == (10, 15)
    d2 = hl.plan_goal(robot_xy=d1.goal_xy, remaining=remaining, speed=sp, now_s=5.0)
    hidden = np.zeros_like(remaining)
    hidden[3:6, 3:6] = True
    assert d2.reason == "waiting"  # for the cells in view (the robot is still settling)
    np.testing.assert_array_equal(d2.discard_mask, hidden)
    assert hl.discarded_cells["hidden_from_xp"] == 9


def test_a_sliver_behind_a_wall_gets_a_standpoint_that_sees_it():
    """The Euclidean-nearest C-space cell of a slot behind a thin wall lies across the wall and
    cannot see the slot: the standpoint must be one that sees it (the old rule took the nearest)."""
    h, w = 30, 40
    free = np.zeros((h, w), bool)
    free[1:-1, 1:-1] = True
    free[10, 1:30] = False  # a slot of rows 8-9 between two thin walls, open at its right end
    free[7, 1:30] = False
    plan = make_plan(free, np.zeros(free.shape, int), [(20, 20)], radius_cells=1.5)  # the slot is too narrow
    remaining = np.zeros(free.shape, bool)
    remaining[8:10, 2:8] = True  # the far left end of the slot
    near = tuple(int(v) for v in plan.nearest_cspace_rc[8, 4])
    assert near[0] > 10 or near[0] < 7  # the old standpoint: across a wall
    exact = StandpointConfig(stop_radius_m=0.0)  # the view of the standpoint cell alone
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=3.5), exact)
    dec = hl.plan_goal(robot_xy=xy_of(plan, (20, 5)), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    assert dec.reason == "new" and dec.goal_kind == "group"
    assert dec.goal_rc != near
    r, c = dec.goal_rc
    assert 7 < r < 10 and c >= 30  # at the slot's open end, in line with the cells
    # a robot stopping 0.2 m off that line (within the follower's tolerance) sees none of the slot:
    # with the stopping disc, no pose sees the cells and they are given up, not driven to
    disc = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=3.5))
    dec = disc.plan_goal(robot_xy=xy_of(plan, (20, 5)), remaining=remaining, speed=speed_of(plan), now_s=0.0)
    assert dec.reason == "complete" and dec.goal_rc is None
    assert disc.discarded_cells["unobservable"] == 12


def test_first_partition_with_reachable_remaining_is_selected():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    speed = speed_of(plan)
    speed[1:4, 12:19] = 0.0  # a dense area inside partition 1, the corridor stays open
    remaining = np.zeros(free.shape, bool)
    remaining[1:3, 13:18] = True  # unseen cells of 1, inside the dense area
    remaining |= lab == 2
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0))
    dec = hl.plan_goal(robot_xy=xy_of(plan, pts[0]), remaining=remaining, speed=speed, now_s=0.0)
    assert dec.branch == (0, 1, 2) and dec.partition == 2
    assert np.isinf(dec.branch_costs[1])
    xy = plan.partitions.points_xy
    ct = (np.linalg.norm(xy[1] - xy[0]) + np.linalg.norm(xy[2] - xy[1])) / 0.5
    assert dec.branch_costs[2] == pytest.approx(ct + 2.0)  # c_m of 1 and 2 (both r_v >= d_max)
    assert dec.blocked_cells == 10


# -- properties ------------------------------------------------------------------------------------
def _map_with_obstacles(seed):
    rng = np.random.default_rng(seed)
    h, w = 24, 32
    free = np.zeros((h, w), bool)
    free[1:-1, 1:-1] = True
    for _ in range(4):
        r, c = rng.integers(2, h - 4), rng.integers(2, w - 4)
        free[r : r + rng.integers(1, 4), c : c + rng.integers(1, 6)] = False
    rr, cc = np.mgrid[0:h, 0:w]
    labels = (rr >= h // 2) * 2 + (cc >= w // 2)
    pts = []
    d_so = ndimage.distance_transform_edt(free)
    for p in range(4):
        m = np.where((labels == p) & free, d_so, -1)
        pts.append(np.unravel_index(np.argmax(m), m.shape))
    return make_plan(free, labels, pts), rng


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), r_v=st.sampled_from([0.5, 1.0, 5.0]), blob=st.booleans())
def test_goal_is_a_reachable_cspace_cell(seed, r_v, blob):
    plan, rng = _map_with_obstacles(seed)
    remaining = plan.grid.free & (rng.random(plan.grid.shape) < 0.6)
    speed = speed_of(plan) * rng.uniform(0.5, 1.5, plan.grid.shape)
    if blob:
        r, c = rng.integers(0, 20), rng.integers(0, 28)
        speed[r : r + 6, c : c + 4] = 0.0
    cs = np.argwhere(plan.cspace_free & (speed > 0))
    robot = tuple(cs[rng.integers(len(cs))])
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=r_v))
    dr = full_dr(plan, speed, robot)
    for k in range(3):
        dec = hl.plan_goal(robot_xy=xy_of(plan, robot), remaining=remaining, speed=speed, now_s=float(k))
        if dec.discard_mask is not None:
            assert not (dec.discard_mask & ~remaining).any()
            remaining = remaining & ~dec.discard_mask
        if dec.goal_rc is None:
            assert dec.reason in ("complete", "none_reachable")
            assert (dec.reason == "complete") == (not (remaining & (plan.partitions.labels >= 0)).any())
            break
        assert plan.cspace_free[dec.goal_rc] and np.isfinite(dr[dec.goal_rc])
        robot = dec.goal_rc  # move there: exercises arrival / wait
        dr = full_dr(plan, speed, robot)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_narrow_band_travel_time_matches_full_fmm(seed):
    plan, rng = _map_with_obstacles(seed)
    speed = speed_of(plan) * rng.uniform(0.2, 3.0, plan.grid.shape)
    cs = np.argwhere(speed > 0)
    src = tuple(int(v) for v in cs[rng.integers(len(cs))])
    cand = cs[rng.choice(len(cs), size=5, replace=False)]
    full = full_dr(plan, speed, src)
    flat = cand[:, 0] * speed.shape[1] + cand[:, 1]
    t = _travel_time(speed, src, flat, resolution_m=RES)
    ref = full[cand[:, 0], cand[:, 1]]
    ok = np.isfinite(t)
    assert ok.any() == np.isfinite(ref).any()
    np.testing.assert_allclose(t[ok], ref[ok], rtol=1e-9, atol=1e-9)
    if ok.any():
        assert np.argmin(t) == np.argmin(ref) or np.isclose(ref[np.argmin(t)], ref.min())


def test_a_nearer_pose_stands_in_for_x_p():
    """Alg. 2 line 2 for a partition mostly seen: the goal is the pose of minimum D_r that sees every
    sample of the remaining cells x_p sees -- here the robot's own cell (nothing occludes, the cells
    are within the 2 m search range) -- and x_p itself stays untried for later."""
    plan = open_room(20, 40)
    remaining = np.zeros(plan.grid.shape, bool)
    remaining[12:15, 4:7] = True
    d_max = float(plan.partitions.d_max_m[0])
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=d_max + 0.01),
                          StandpointConfig(standpoint_range_m=2.0))
    sp = speed_of(plan)
    d1 = hl.plan_goal(robot_xy=xy_of(plan, (10, 2)), remaining=remaining, speed=sp, now_s=0.0)
    assert d1.goal_kind == "x_p" and d1.goal_rc == (10, 2) != (10, 20)
    far = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=d_max + 0.01),
                           StandpointConfig(standpoint_range_m=2.0))
    d_far = far.plan_goal(robot_xy=xy_of(plan, (10, 37)), remaining=remaining, speed=sp, now_s=0.0)
    # from the far side: the cell of minimum D_r among x_p and the cells whose stopping discs are
    # within 2 m of all 9 cells
    grp = np.argwhere(remaining)
    rr, cc = np.nonzero(plan.cspace_free)
    sees_all = disc_within(plan, rr, cc, grp, 20.0).all(axis=1)
    sees_all |= (rr == 10) & (cc == 20)
    dr = full_dr(plan, sp, (10, 37))
    best = int(np.argmin(np.where(sees_all, dr[rr, cc], np.inf)))
    assert d_far.goal_rc == (rr[best], cc[best]) and dr[d_far.goal_rc] <= dr[10, 20]
    d2 = hl.plan_goal(robot_xy=d1.goal_xy, remaining=remaining, speed=sp, now_s=1.0)
    assert d2.reason == "waiting" and not hl.tried_mask[10, 20] and hl.tried_mask[10, 2]


# -- the order of the partitions (tour) and when a goal is due -------------------------------------
def test_the_tour_goes_to_the_far_end_first_where_eq2_goes_next_door():
    # six strips in a chain, robot in strip 2; strips 0, 3, 4 and 5 are unseen. Eq. (2) takes the
    # cheapest branch (strip 3, next door) and must come back across the map for strip 0: 3 + 5
    # strip widths; the tour does strip 0 first and sweeps 3-5 after: 2 + 5 widths
    free, labels, pts = strips(w=61, n=6)
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    remaining = np.isin(lab, [0, 3, 4, 5])
    robot = xy_of(plan, pts[2])
    kw = dict(robot_xy=robot, remaining=remaining, speed=speed_of(plan), now_s=0.0)
    branch = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0, partition_order="branch"))
    tour = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0, partition_order="tour"))
    assert branch.plan_goal(**kw).partition == 3
    dec = tour.plan_goal(**kw)
    assert dec.partition == 0 and dec.branch == (2, 1, 0)
    with pytest.raises(ConfigError, match="partition_order"):
        HighLevelConfig(visibility_range_m=5.0, partition_order="nearest")


def test_a_goal_is_due_when_its_cells_are_seen_or_the_robot_arrives():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    remaining = lab == 3
    hl = HighLevelPlanner(plan, HighLevelConfig(visibility_range_m=5.0), XP_ONLY)  # the goal is x_p
    robot = xy_of(plan, pts[0])
    assert not hl.goal_due(robot_xy=robot, remaining=remaining, now_s=0.0)  # no goal yet
    dec = hl.plan_goal(robot_xy=robot, remaining=remaining, speed=speed_of(plan), now_s=0.0)
    assert dec.partition == 3 and dec.goal_kind == "x_p"
    assert not hl.goal_due(robot_xy=robot, remaining=remaining, now_s=0.5)
    partly = remaining & (np.arange(free.shape[1])[None, :] < 37)
    assert not hl.goal_due(robot_xy=robot, remaining=partly, now_s=0.5)  # some of its cells left
    assert hl.goal_due(robot_xy=robot, remaining=np.zeros_like(remaining), now_s=0.5)  # all seen
    assert hl.goal_due(robot_xy=dec.goal_xy, remaining=remaining, now_s=0.5)  # arrived
    # at the goal with cells in view still unseen: the eq. (5) wait, due again once settled
    at = hl.plan_goal(robot_xy=dec.goal_xy, remaining=remaining, speed=speed_of(plan), now_s=1.0)
    assert at.reason == "waiting"
    settle = hl.config.settle_s
    assert not hl.goal_due(robot_xy=dec.goal_xy, remaining=remaining, now_s=1.0 + settle / 2)
    assert hl.goal_due(robot_xy=dec.goal_xy, remaining=remaining, now_s=1.0 + settle)


def test_a_crowd_that_cuts_everything_off_is_watched_again_instead_of_ending_the_mission():
    free, labels, pts = strips()
    plan = make_plan(free, labels, pts)
    lab = plan.partitions.labels
    col = np.arange(free.shape[1])[None, :]
    remaining = (lab == 0) & (col < 7)  # behind the area, beyond r_v from its far edge
    speed = speed_of(plan)
    speed[:, 8:12] = 0.0  # a dense area across the map between partitions 0 and 1
    area = np.argwhere(free & (col >= 8) & (col < 12))
    cfg = HighLevelConfig(visibility_range_m=0.4)  # the area is in sight from its edge, nothing behind it
    hl = HighLevelPlanner(plan, cfg)
    robot = xy_of(plan, pts[2])
    kw = dict(remaining=remaining, speed=speed, dense_areas=((7, area),))
    dec = hl.plan_goal(robot_xy=robot, now_s=0.0, **kw)
    assert dec.reason == "new" and dec.goal_kind == "lookout"
    at = dec.goal_xy
    watch = hl.plan_goal(robot_xy=at, now_s=1.0, **kw)
    assert watch.reason == "waiting" and watch.t_wait_s > 0
    t_end = 1.0 + watch.t_wait_s
    assert hl.plan_goal(robot_xy=at, now_s=t_end, **kw).reason == "none_reachable"  # watched, closed
    again = hl.plan_goal(robot_xy=at, now_s=t_end + cfg.relook_s, **kw)
    assert again.reason == "new" and again.goal_kind == "lookout"  # a new round: the crowd may leave
