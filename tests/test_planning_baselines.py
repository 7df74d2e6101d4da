"""Baseline strategies Greedy and MADP (Sec. 8.1.3, 8.3) on real offline plans of hand-built grids."""

from __future__ import annotations

import math

import numpy as np
import pytest
import skfmm
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_offline_support import grid_from_occ

from common.errors import ConfigError
from common.geometry import Pose2D
from common.mission.convert import AreaView
from common.offline.plan import build_offline_plan, monitor_target
from common.planning.baselines import GreedyConfig, GreedyStrategy, MadpStrategy, PartitionArea
from common.planning.fmm import plan_path
from common.planning.strategies import STRATEGIES, MadaStrategy, StrategyConfig, WorldView, make_strategy
from common.planning.velocity_map import static_speed
from common.robot import RobotConfig

ROBOT = RobotConfig()
CFG = StrategyConfig(visibility_range_m=3.0)
RES = 0.1


def room(h: int = 50, w: int = 100):
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return grid_from_occ(occ, RES, "room")


def two_rooms_wide():
    """Two 3.9 m x 3.8 m rooms split by wall column 40 with a 1.2 m door (rows 14..25)."""
    occ = np.zeros((40, 81), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 40] = True
    occ[14:26, 40] = False
    return grid_from_occ(occ, RES, "two_rooms_wide")


def hall():
    """A 16 m x 12 m hall with pillars and a half wall: big enough for the FMM window to matter."""
    occ = np.zeros((120, 160), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for r in (30, 60, 90):
        for c in (30, 70, 110):
            occ[r - 3 : r + 3, c - 3 : c + 3] = True
    occ[20:100, 135] = True
    return grid_from_occ(occ, RES, "hall")


ROOM = build_offline_plan(room(), robot=ROBOT)
HALL = build_offline_plan(hall(), robot=ROBOT)
TWO = build_offline_plan(two_rooms_wide(), robot=ROBOT)
P3 = 3  # the bottom-left partition of the right room (rows 1..14, cols 41..55)


def xy_of(plan, rc) -> tuple[float, float]:
    x, y = plan.grid.points_from_cells(np.array([rc]))[0]
    return float(x), float(y)


def view(plan, robot_rc, remaining, *, areas=(), obstacles=(), radii=(), stamp_s=0.0) -> WorldView:
    x, y = xy_of(plan, robot_rc)
    return WorldView(
        stamp_s=stamp_s,
        step=0,
        robot=Pose2D(x, y, 0.0),
        areas=tuple(areas),
        obstacles_xy=np.asarray(obstacles, dtype=np.float64).reshape(-1, 2),
        obstacle_radii_m=np.asarray(radii, dtype=np.float64).reshape(-1),
        remaining=remaining,
    )


def blob(shape, r0, r1, c0, c1) -> np.ndarray:
    m = np.zeros(shape, dtype=bool)
    m[r0:r1, c0:c1] = True
    return m


def brute_force_goal(plan, speed, robot_rc, remaining, *, with_time=False):
    """Reference: full-map FMM from the robot; argmin of D_r over the frontier standpoints."""
    phi = np.ones(speed.shape)
    phi[robot_rc] = 0.0
    T = skfmm.travel_time(np.ma.MaskedArray(phi, speed <= 0), np.where(speed > 0, speed, 1.0), dx=RES)
    seen = plan.grid.free & ~remaining
    pad = np.pad(seen, 1)
    h, w = speed.shape
    nb = np.zeros_like(seen)
    for dr in range(3):
        for dc in range(3):
            nb |= pad[dr : dr + h, dc : dc + w]
    rr, cc = np.nonzero(remaining & nb)
    near = plan.nearest_cspace_rc[rr, cc]
    t = np.ma.filled(T[near[:, 0], near[:, 1]], np.inf)
    k = int(np.argmin(t))
    rc = (int(near[k, 0]), int(near[k, 1]))
    return (rc, float(t[k]), T) if with_time else rc


# A: 3x3 unseen blob 2.0 m right of the robot; B: 3x3 blob 2.4 m left of it
ROBOT_RC = (25, 50)
BLOB_A = blob(ROOM.grid.shape, 24, 27, 70, 73)
BLOB_B = blob(ROOM.grid.shape, 24, 27, 24, 27)


# --------------------------------------------------------------------------- registry / config
def test_registry_builds_the_three_strategies_and_rejects_unknown_names():
    built = {name: make_strategy(name, TWO, robot=ROBOT, cfg=CFG) for name in ("mada", "greedy", "madp")}
    assert {n: s.name for n, s in built.items()} == {"mada": "mada", "greedy": "greedy", "madp": "madp"}
    assert isinstance(built["greedy"], GreedyStrategy)
    assert isinstance(built["madp"], MadpStrategy) and isinstance(built["madp"], MadaStrategy)
    assert set(STRATEGIES) >= {"mada", "greedy", "madp"}
    with pytest.raises(ConfigError, match=r"greedy, .*mada, .*madp"):
        make_strategy("bogus", TWO, robot=ROBOT, cfg=CFG)


def test_config_validation():
    for bad in (dict(o_th=1.5), dict(o_th=-0.1), dict(madp_min_share=2.0), dict(o_th=float("nan"))):
        with pytest.raises(ConfigError):
            StrategyConfig(visibility_range_m=3.0, **bad)
    for bad in (dict(goal_tolerance_m=-1.0), dict(fmm_order=3), dict(goal_tolerance_m=True)):
        with pytest.raises(ConfigError):
            GreedyConfig(**bad)
    assert StrategyConfig(visibility_range_m=3.0).o_th == 0.10


# --------------------------------------------------------------------------- Greedy
def test_greedy_goal_is_the_frontier_cell_nearest_by_travel_time():
    g = GreedyStrategy(ROOM, robot=ROBOT, cfg=CFG)
    rem = BLOB_A | BLOB_B
    v = view(ROOM, ROBOT_RC, rem)
    speed = g.velocity_map(v)
    d = g.goal(v, speed, force=False)
    assert d.reason == "new" and d.goal_kind == "frontier"
    assert d.goal_rc == (25, 70) == brute_force_goal(ROOM, speed, ROBOT_RC, rem)
    assert d.goal_xy == pytest.approx(xy_of(ROOM, (25, 70)))
    assert d.discard_mask is None and d.blocked_cells == 0 and d.branch == ()


def test_greedy_wavefront_surrounds_a_visible_obstacle():
    g = GreedyStrategy(ROOM, robot=ROBOT, cfg=CFG)
    rem = BLOB_A | BLOB_B
    person = xy_of(ROOM, (25, 60))  # between the robot and A; inflated to 0.5 + 1.5 * 0.2 = 0.8 m
    v = view(ROOM, ROBOT_RC, rem, obstacles=[person], radii=[0.5])
    speed = g.velocity_map(v)
    d = g.goal(v, speed, force=False)
    # around the person A costs more than B straight ahead on the left
    assert d.goal_rc == (25, 26) == brute_force_goal(ROOM, speed, ROBOT_RC, rem)
    # with only A left, A is still reached, and the path goes around the person
    g2 = GreedyStrategy(ROOM, robot=ROBOT, cfg=CFG)
    v2 = view(ROOM, ROBOT_RC, BLOB_A, obstacles=[person], radii=[0.5])
    d2 = g2.goal(v2, speed, force=False)
    assert d2.goal_rc == brute_force_goal(ROOM, speed, ROBOT_RC, BLOB_A)
    assert d2.goal_rc in {(24, 70), (26, 70)}  # a corner of A: the way round passes above or below
    path = plan_path(speed, grid=ROOM.grid, goal_xy=d2.goal_xy, start_xy=v2.robot.xy).points_xy
    assert np.hypot(*(path - np.asarray(person)).T).min() > 0.7
    assert np.abs(path[:, 1] - person[1]).max() > 0.7  # it leaves the straight line


def test_greedy_ignores_dynamic_areas():
    g = GreedyStrategy(TWO, robot=ROBOT, cfg=CFG)
    cells = np.argwhere(TWO.partitions.labels == P3).astype(np.int32)
    dense = AreaView(area_id=7, cells_rc=cells, n_obstacles=3, density=0.9, dense=True)
    v = view(TWO, (20, 20), monitor_target(TWO.grid, xy_of(TWO, (20, 20))), areas=[dense])
    speed = g.velocity_map(v)
    np.testing.assert_array_equal(speed, static_speed(TWO))
    assert (speed[TWO.cspace_free] > 0).all()
    # MADA blocks the same dense area
    mada = MadaStrategy(TWO, robot=ROBOT, cfg=CFG).velocity_map(v)
    assert (mada[cells[:, 0], cells[:, 1]] == 0).all()


def test_greedy_reports_complete_when_nothing_remains():
    g = GreedyStrategy(ROOM, robot=ROBOT, cfg=CFG)
    v = view(ROOM, ROBOT_RC, np.zeros(ROOM.grid.shape, dtype=bool))
    d = g.goal(v, g.velocity_map(v), force=False)
    assert d.reason == "complete" and d.goal_xy is None and d.goal_rc is None and d.blocked_cells == 0


def test_greedy_none_reachable_when_the_frontier_is_cut_off():
    g = GreedyStrategy(TWO, robot=ROBOT, cfg=CFG)
    rem = blob(TWO.grid.shape, 5, 10, 60, 70)  # in the right room
    door = [xy_of(TWO, (r, 40)) for r in (16, 20, 24)]  # people fill the door
    v = view(TWO, (20, 20), rem, obstacles=door, radii=[0.3, 0.3, 0.3])
    d = g.goal(v, g.velocity_map(v), force=False)
    assert d.reason == "none_reachable" and d.goal_rc is None
    assert d.blocked_cells == int(rem.sum())


def test_greedy_hysteresis_force_and_reselection():
    g = GreedyStrategy(ROOM, robot=ROBOT, cfg=CFG)
    rem = BLOB_A | BLOB_B
    v = view(ROOM, ROBOT_RC, rem)
    speed = g.velocity_map(v)
    assert g.goal(v, speed, force=False).goal_rc == (25, 70)
    # the robot moved towards B: B is now nearer, but A is kept while its cells are unseen
    v = view(ROOM, (25, 45), rem)
    d = g.goal(v, speed, force=False)
    assert d.reason == "kept" and d.goal_rc == (25, 70)
    assert brute_force_goal(ROOM, speed, (25, 45), rem) == (25, 26)
    # forced: re-selected from scratch
    d = g.goal(v, speed, force=True)
    assert d.reason == "new" and d.goal_rc == (25, 26)
    # B seen: the goal moves on to A
    d = g.goal(view(ROOM, (25, 45), BLOB_A), speed, force=False)
    assert d.reason == "new" and d.goal_rc == (25, 70)
    # A's goal made unreachable by a person standing on it: re-selected
    rem2 = BLOB_A | blob(ROOM.grid.shape, 40, 43, 70, 73)
    v = view(ROOM, (25, 45), rem2, obstacles=[xy_of(ROOM, (25, 70))], radii=[0.3])
    d = g.goal(v, g.velocity_map(v), force=False)
    assert d.reason == "new" and d.goal_rc != (25, 70)


def test_greedy_arrival_discards_unseen_cells_and_does_not_repeat():
    g = GreedyStrategy(ROOM, robot=ROBOT, cfg=CFG)
    rem = BLOB_A | BLOB_B
    speed = static_speed(ROOM)
    assert g.goal(view(ROOM, ROBOT_RC, rem), speed, force=False).goal_rc == (25, 70)
    d = g.goal(view(ROOM, (25, 70), rem), speed, force=False)  # arrived; A still unseen
    assert d.reason == "new" and d.goal_rc == (25, 26)
    np.testing.assert_array_equal(d.discard_mask, BLOB_A)
    assert g.tried_mask[25, 70]
    rem &= ~d.discard_mask
    d = g.goal(view(ROOM, (25, 26), rem), speed, force=False)
    np.testing.assert_array_equal(d.discard_mask, BLOB_B)
    assert d.reason == "complete"
    g.reset()
    assert not g.tried_mask.any()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(1, 45), st.integers(1, 95), st.integers(1, 6), st.integers(1, 6)),
                min_size=1, max_size=4))
def test_greedy_never_loops_on_cells_it_cannot_see(rects):
    """The robot reaches every goal but never sees anything: the mission still ends."""
    g = GreedyStrategy(ROOM, robot=ROBOT, cfg=CFG)
    rem = np.zeros(ROOM.grid.shape, dtype=bool)
    for r, c, dh, dw in rects:
        rem[r : r + dh, c : c + dw] = True
    rem &= ROOM.grid.free
    total = int(rem.sum())
    speed = static_speed(ROOM)
    pos, discarded = ROBOT_RC, 0
    for _ in range(400):
        d = g.goal(view(ROOM, pos, rem), speed, force=False)
        if d.discard_mask is not None:
            assert not (d.discard_mask & ~rem).any()
            discarded += int(d.discard_mask.sum())
            rem &= ~d.discard_mask
        if d.reason == "complete":
            break
        assert d.reason in ("new", "kept") and ROOM.cspace_free[d.goal_rc]
        pos = d.goal_rc  # teleport to the goal
    assert d.reason == "complete" and discarded == total and not rem.any()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["two_rooms", "hall"]),
    st.integers(0, 100_000),
    st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1), st.integers(1, 4), st.integers(1, 8)),
             min_size=1, max_size=3),
    st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), max_size=4),
)
def test_greedy_windowed_wavefront_matches_a_full_map_fmm(which, k, rects, people):
    plan = TWO if which == "two_rooms" else HALL
    h, w = plan.grid.shape
    cs = np.argwhere(plan.cspace_free)
    robot_rc = tuple(int(v) for v in cs[k % cs.shape[0]])
    rem = np.zeros((h, w), dtype=bool)
    for fr, fc, dh, dw in rects:
        r, c = int(fr * (h - 2)) + 1, int(fc * (w - 2)) + 1
        rem[r : r + dh, c : c + dw] = True
    rem &= plan.grid.free
    g = GreedyStrategy(plan, robot=ROBOT, cfg=CFG)
    cells = [(int(fr * (h - 6)) + 3, int(fc * (w - 6)) + 3) for fr, fc in people]
    obstacles = [xy_of(plan, p) for p in cells if max(abs(p[0] - robot_rc[0]), abs(p[1] - robot_rc[1])) > 8]
    v = view(plan, robot_rc, rem, obstacles=obstacles, radii=[0.2] * len(obstacles))
    speed = g.velocity_map(v)
    d = g.goal(v, speed, force=False)
    if not rem.any():
        assert d.reason == "complete"
        return
    _, t_min, T = brute_force_goal(plan, speed, robot_rc, rem, with_time=True)
    if not np.isfinite(t_min):
        assert d.reason == "none_reachable"
        return
    assert d.reason == "new"
    assert float(T[d.goal_rc]) == pytest.approx(t_min, rel=1e-9, abs=1e-12)


# --------------------------------------------------------------------------- MADP
def zero_cspace(speed, plan) -> set[tuple[int, int]]:
    return {tuple(c) for c in np.argwhere((speed == 0) & plan.cspace_free).tolist()}


NO_SAFETY = StrategyConfig(visibility_range_m=3.0, safety_factor=0.0)  # obstacle discs = the footprint


def test_madp_blocks_the_whole_partition_where_mada_blocks_the_area():
    labels = TWO.partitions.labels
    rect = np.argwhere(blob(TWO.grid.shape, 4, 11, 44, 51)).astype(np.int32)
    assert (labels[rect[:, 0], rect[:, 1]] == P3).all()
    person = xy_of(TWO, (7, 47))
    area = AreaView(area_id=4, cells_rc=rect, n_obstacles=1, density=0.4, dense=True)
    v = view(TWO, (20, 20), monitor_target(TWO.grid, xy_of(TWO, (20, 20))), areas=[area],
             obstacles=[person], radii=[0.3])
    mada = MadaStrategy(TWO, robot=ROBOT, cfg=NO_SAFETY)
    madp = MadpStrategy(TWO, robot=ROBOT, cfg=NO_SAFETY)
    F_mada, F_madp = mada.velocity_map(v), madp.velocity_map(v)
    disc = zero_cspace(MadaStrategy(TWO, robot=ROBOT, cfg=NO_SAFETY).velocity_map(
        view(TWO, (20, 20), v.remaining, obstacles=[person], radii=[0.3])), TWO)
    assert disc and disc <= {tuple(c) for c in rect.tolist()}
    rect_c = {tuple(c) for c in rect.tolist() if TWO.cspace_free[tuple(c)]}
    part_c = {tuple(c) for c in np.argwhere((labels == P3) & TWO.cspace_free).tolist()}
    assert zero_cspace(F_mada, TWO) == rect_c | disc
    assert zero_cspace(F_madp, TWO) == part_c | disc
    assert len(part_c) > 2 * len(rect_c | disc)
    (pa,) = madp.partition_areas(v)
    assert isinstance(pa, PartitionArea)
    assert pa.partition == pa.area_id == P3 and pa.n_obstacles == 1 and pa.dense
    assert pa.source_area_ids == (4,)
    assert pa.density == pytest.approx(math.pi * 0.09 / 0.01 / TWO.partitions.cell_counts[P3])
    assert pa.cells_rc.shape[0] == TWO.partitions.cell_counts[P3]
    # outside the blocked sets both maps equal the free-space speed D_so + n_max + 1
    free_both = TWO.cspace_free & (F_madp > 0)
    np.testing.assert_allclose(F_madp[free_both], F_mada[free_both])


def test_madp_partition_density_against_o_th_and_slowdown_when_not_dense():
    rect = np.argwhere(blob(TWO.grid.shape, 3, 11, 43, 51)).astype(np.int32)
    area = AreaView(area_id=4, cells_rc=rect, n_obstacles=1, density=0.4, dense=True)
    person = xy_of(TWO, (7, 47))
    v = view(TWO, (20, 20), monitor_target(TWO.grid, xy_of(TWO, (20, 20))), areas=[area],
             obstacles=[person], radii=[0.3])
    lax_cfg = StrategyConfig(visibility_range_m=3.0, o_th=0.5, safety_factor=0.0)
    lax = MadpStrategy(TWO, robot=ROBOT, cfg=lax_cfg)
    (pa,) = lax.partition_areas(v)
    assert not pa.dense
    F = lax.velocity_map(v)
    in_p = (TWO.partitions.labels == P3) & TWO.cspace_free & (F > 0)
    assert in_p.sum() > 60
    np.testing.assert_allclose(F[in_p], 1.0)  # n_max - n_i + 1 with one obstacle: slower than free space
    # a remembered area with nobody in sight: dynamic but empty, so not dense
    empty = view(TWO, (20, 20), v.remaining, areas=[area])
    (pb,) = MadpStrategy(TWO, robot=ROBOT, cfg=CFG).partition_areas(empty)
    assert pb.n_obstacles == 0 and pb.density == 0.0 and not pb.dense


def test_madp_maps_an_area_to_every_partition_holding_a_large_share():
    labels = TWO.partitions.labels
    madp = MadpStrategy(TWO, robot=ROBOT, cfg=CFG)
    rem = monitor_target(TWO.grid, xy_of(TWO, (20, 20)))
    # straddling the border of partitions 3 and 0 (about half each)
    cells = np.argwhere(blob(TWO.grid.shape, 5, 9, 50, 60)).astype(np.int32)
    share = np.bincount(labels[cells[:, 0], cells[:, 1]], minlength=11) / cells.shape[0]
    assert share[3] > 0.25 and share[0] > 0.25
    got = madp.partition_areas(view(TWO, (20, 20), rem, areas=[AreaView(1, cells, 0, 0.0, False)]))
    assert [a.partition for a in got] == [0, 3]
    # a small spill into a neighbour (< 25 %) does not make it dynamic
    cells = np.argwhere(blob(TWO.grid.shape, 5, 9, 44, 56)).astype(np.int32)
    share = np.bincount(labels[cells[:, 0], cells[:, 1]], minlength=11) / cells.shape[0]
    assert 0 < share[0] < 0.25
    got = madp.partition_areas(view(TWO, (20, 20), rem, areas=[AreaView(1, cells, 0, 0.0, False)]))
    assert [a.partition for a in got] == [3]
    assert madp.partition_areas(view(TWO, (20, 20), rem)) == ()


def test_madp_never_walls_the_robot_in():
    rect = np.argwhere(blob(TWO.grid.shape, 3, 11, 43, 51)).astype(np.int32)
    area = AreaView(area_id=4, cells_rc=rect, n_obstacles=1, density=0.4, dense=True)
    person = xy_of(TWO, (7, 47))
    cand = np.argwhere((TWO.partitions.labels == P3) & TWO.cspace_free)
    far = np.hypot(*(TWO.grid.points_from_cells(cand) - np.asarray(person)).T)
    robot_rc = tuple(int(c) for c in cand[int(np.argmax(far))])  # inside partition 3, away from the person
    assert far.max() > 0.8
    rem = monitor_target(TWO.grid, xy_of(TWO, (20, 20))) & (TWO.partitions.labels == 1)
    v = view(TWO, robot_rc, rem, areas=[area], obstacles=[person], radii=[0.3])
    madp = MadpStrategy(TWO, robot=ROBOT, cfg=CFG)
    (pa,) = madp.partition_areas(v)
    assert not pa.dense
    F = madp.velocity_map(v)
    assert F[robot_rc] > 0
    d = madp.goal(v, F, force=False)
    assert d.goal_rc is not None and TWO.partitions.labels[d.goal_rc] == 1


def test_madp_goal_avoids_the_dense_partition():
    labels = TWO.partitions.labels
    rect = np.argwhere(blob(TWO.grid.shape, 3, 11, 43, 51)).astype(np.int32)
    area = AreaView(area_id=4, cells_rc=rect, n_obstacles=1, density=0.4, dense=True)
    person = xy_of(TWO, (7, 47))
    rem = TWO.grid.free & np.isin(labels, [P3, 4])  # unseen: partition 3 and its neighbour 4
    v = view(TWO, (20, 20), rem, areas=[area], obstacles=[person], radii=[0.3])
    madp = MadpStrategy(TWO, robot=ROBOT, cfg=CFG)
    d = madp.goal(v, madp.velocity_map(v), force=False)
    # the goal serves partition 4 (its x_p, or a nearer pose that sees what is left of it), never a
    # cell of the dense one
    assert d.goal_rc is not None and d.partition == 4 and labels[d.goal_rc] != P3
    assert not (rect == np.array(d.goal_rc)).all(axis=1).any()
    assert d.blocked_cells >= int((rem & (labels == P3)).sum()) - 5


# --------------------------------------------------------------------------- all strategies
TARGET = monitor_target(TWO.grid, xy_of(TWO, (20, 20)))
CSPACE_RC = np.argwhere(TWO.cspace_free)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, CSPACE_RC.shape[0] - 1), st.booleans())
def test_every_strategy_returns_goals_on_cspace_cells(k, with_person):
    robot_rc = tuple(int(v) for v in CSPACE_RC[k])
    rr, cc = np.mgrid[0 : TWO.grid.shape[0], 0 : TWO.grid.shape[1]]
    rem = TARGET & (np.hypot(rr - robot_rc[0], cc - robot_rc[1]) > 15)
    rect = np.argwhere(blob(TWO.grid.shape, 3, 11, 43, 51)).astype(np.int32)
    areas = [AreaView(area_id=4, cells_rc=rect, n_obstacles=1, density=0.4, dense=True)]
    obstacles = [xy_of(TWO, (7, 47))] if with_person else []
    v = view(TWO, robot_rc, rem, areas=areas, obstacles=obstacles, radii=[0.3] * len(obstacles))
    for name in ("mada", "greedy", "madp"):
        s = make_strategy(name, TWO, robot=ROBOT, cfg=CFG)
        d = s.goal(v, s.velocity_map(v), force=False)
        assert d.reason in ("new", "none_reachable", "complete"), name
        if d.goal_rc is not None:
            assert TWO.cspace_free[d.goal_rc], name
            assert d.goal_xy == pytest.approx(xy_of(TWO, d.goal_rc)), name
        else:
            assert d.reason != "new", name
    greedy = make_strategy("greedy", TWO, robot=ROBOT, cfg=CFG)
    assert greedy.goal(v, greedy.velocity_map(v), force=False).goal_rc is not None  # nobody cuts it off


def test_a_strategy_name_registered_twice_is_refused():
    """Each strategy registers itself at its class (`common.registry`); a second "greedy" is refused."""
    before = STRATEGIES["greedy"]
    with pytest.raises(ConfigError, match="registered twice"):
        STRATEGIES.register("greedy")(MadaStrategy)
    assert STRATEGIES["greedy"] is before
    assert set(STRATEGIES) == {"mada", "greedy", "madp", "m-sfmm", "mada-sfmm", "cbdb", "dd"}
