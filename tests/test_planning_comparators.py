"""The paper's comparators (Sec. 8.3.2 dd, 8.4.1 CBDB, 8.4.2 SFMM) on hand-built grids."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_offline_support import grid_from_occ

from common.errors import ConfigError
from common.geometry import Pose2D
from common.mission.convert import AreaView
from common.offline.plan import build_offline_plan, monitor_target
from common.planning.cbdb import CbdbConfig, CbdbStrategy, blockages
from common.planning.dijkstra import NEAR_WALL_SPEED, DdStrategy, dijkstra_distance_m
from common.planning.fmm import plan_path
from common.planning.goals import GoalDecision
from common.planning.social import (
    MadaSfmmStrategy,
    MSfmmStrategy,
    SocialConfig,
    VelocityEstimator,
    social_space,
    social_speed,
)
from common.planning.strategies import STRATEGIES, MadaStrategy, StrategyConfig, WorldView, make_strategy
from common.robot import RobotConfig

ROBOT = RobotConfig()
CFG = StrategyConfig(visibility_range_m=3.0)
RES = 0.1


def walls(h: int, w: int) -> np.ndarray:
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ


OPEN = build_offline_plan(grid_from_occ(walls(60, 100), RES, "open"), robot=ROBOT)  # 10 m x 6 m
_corr = walls(24, 100)  # a 2.2 m wide, 10 m long corridor
CORRIDOR = build_offline_plan(grid_from_occ(_corr, RES, "corridor"), robot=ROBOT)


def view(plan, xy, *, areas=(), obstacles=(), radii=None, stamp_s=0.0, remaining=None) -> WorldView:
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 2)
    rad = np.full(obs.shape[0], 0.2) if radii is None else np.asarray(radii, dtype=np.float64)
    rem = monitor_target(plan.grid, xy) if remaining is None else remaining
    return WorldView(stamp_s=stamp_s, step=0, robot=Pose2D(xy[0], xy[1], 0.0), areas=tuple(areas),
                     obstacles_xy=obs, obstacle_radii_m=rad, remaining=rem)


def cell_xy(plan, r, c) -> np.ndarray:
    return plan.grid.points_from_cells(np.array([[r, c]]))[0]


# --------------------------------------------------------------------------- registry
def test_comparators_are_registered():
    assert {"m-sfmm", "mada-sfmm", "cbdb", "dd"} <= set(STRATEGIES)
    kinds = {"m-sfmm": MSfmmStrategy, "mada-sfmm": MadaSfmmStrategy, "cbdb": CbdbStrategy, "dd": DdStrategy}
    for name, cls in kinds.items():
        s = make_strategy(name, OPEN, robot=ROBOT, cfg=CFG)
        assert isinstance(s, cls) and s.name == name
        v = view(OPEN, (1.0, 3.0), obstacles=[(5.0, 3.0)])
        F = s.velocity_map(v)
        assert F.shape == OPEN.grid.shape and np.all(F[~OPEN.cspace_free] == 0)
        d = s.goal(v, F, force=False)
        assert isinstance(d, GoalDecision) and d.goal_rc is not None and F[d.goal_rc] > 0


# --------------------------------------------------------------------------- SFMM social space
def test_social_space_is_the_gaussian_of_a_still_person():
    cfg = SocialConfig(amplitude=0.6, sigma_side_m=0.5)
    person = cell_xy(OPEN, 30, 50)
    F = np.full(OPEN.grid.shape, 2.0)
    Fs = social_speed(F, grid=OPEN.grid, people_xy=person[None], cfg=cfg)
    for dc in (0, 3, 5, 10):
        d = dc * RES
        expected = 2.0 * (1 - 0.6 * math.exp(-d * d / (2 * 0.5**2)))
        assert Fs[30, 50 + dc] == pytest.approx(expected, rel=1e-9)
        assert Fs[30 + dc, 50] == pytest.approx(expected, rel=1e-9)  # symmetric when still
    assert Fs[30, 50] == pytest.approx(2.0 * 0.4)  # 1 - A at the person
    assert Fs[30, 50 + 20] == pytest.approx(2.0)  # beyond the 3-sigma bbox: unchanged
    assert Fs[30, 52] < Fs[30, 55] < Fs[30, 60] <= 2.0  # farther = closer to the original


def test_social_space_is_larger_ahead_of_a_moving_person():
    cfg = SocialConfig()
    person = cell_xy(OPEN, 30, 50)
    g = social_space(grid=OPEN.grid, people_xy=person[None], velocities_xy=np.array([[0.5, 0.0]]), cfg=cfg)
    ahead, behind, side = g[30, 56], g[30, 44], g[36, 50]
    assert ahead > behind and ahead > side
    s_head = max(cfg.sigma_head_m, cfg.head_per_speed_s * 0.5)
    assert ahead == pytest.approx(math.exp(-(0.6**2) / (2 * s_head**2)))
    assert behind == pytest.approx(math.exp(-(0.6**2) / (2 * cfg.sigma_rear_m**2)))
    assert side == pytest.approx(math.exp(-(0.6**2) / (2 * cfg.sigma_side_m**2)))
    # moving along +y: the long side turns with the heading
    g2 = social_space(grid=OPEN.grid, people_xy=person[None], velocities_xy=np.array([[0.0, 0.5]]), cfg=cfg)
    assert g2[36, 50] == pytest.approx(ahead) and g2[24, 50] == pytest.approx(behind)


@settings(max_examples=25, deadline=None)
@given(
    people=st.lists(st.tuples(st.floats(0.5, 9.5), st.floats(0.5, 5.5), st.floats(-1, 1), st.floats(-1, 1)),
                    min_size=0, max_size=5),
    a=st.floats(0.0, 0.95),
)
def test_social_speed_lowers_but_never_blocks(people, a):
    arr = np.array(people, dtype=np.float64).reshape(-1, 4)
    F = np.asarray(OPEN.d_so_m) * OPEN.cspace_free
    Fs = social_speed(F, grid=OPEN.grid, people_xy=arr[:, :2], velocities_xy=arr[:, 2:],
                      cfg=SocialConfig(amplitude=a))
    assert np.all(Fs <= F + 1e-12) and np.all(Fs >= (1 - a) * F - 1e-12)
    assert np.array_equal(Fs > 0, F > 0)


def test_social_config_validation():
    with pytest.raises(ConfigError):
        SocialConfig(amplitude=1.0)
    with pytest.raises(ConfigError):
        SocialConfig(sigma_rear_m=0.0)


def test_velocity_estimator_matches_nearest():
    est = VelocityEstimator(0.6)
    assert np.array_equal(est.update(np.array([[1.0, 1.0], [4.0, 4.0]]), 0.0), np.zeros((2, 2)))
    vel = est.update(np.array([[4.0, 4.1], [1.05, 1.0], [8.0, 8.0]]), 0.5)
    assert np.allclose(vel, [[0.0, 0.2], [0.1, 0.0], [0.0, 0.0]])


def test_sfmm_strategies_differ_only_in_dynamic_areas():
    rr, cc = np.mgrid[20:40, 60:80]
    area = AreaView(1, np.stack([rr.ravel(), cc.ravel()], 1).astype(np.int32), 3, 0.5, True)
    v = view(OPEN, (1.0, 3.0), areas=[area], obstacles=[(3.0, 3.0)])
    Fm = MSfmmStrategy(OPEN, robot=ROBOT, cfg=CFG).velocity_map(v)
    Fa = MadaSfmmStrategy(OPEN, robot=ROBOT, cfg=CFG).velocity_map(v)
    Fmada = MadaStrategy(OPEN, robot=ROBOT, cfg=CFG).velocity_map(v)
    assert np.all(Fa[20:40, 60:80] == 0) and np.all(Fm[25:35, 65:75] > 0)  # the dense area only in mada-sfmm
    near = (slice(25, 36), slice(22, 39))
    assert np.all(Fa[near] <= Fmada[near]) and np.any(Fa[near] < Fmada[near])  # the social space
    assert np.array_equal(Fa[:, :10], Fmada[:, :10])  # far from the person: eq. (6) unchanged


# --------------------------------------------------------------------------- CBDB
def test_blockages_cluster_discs():
    labels, counts = blockages(OPEN.grid, np.array([[3.0, 3.0], [4.0, 3.0], [8.0, 3.0]]), 1.0)
    assert labels.max() == 2 and sorted(counts[1:].tolist()) == [1, 2]
    assert labels[30, 35] == labels[30, 25] > 0 and labels[30, 80] not in (0, labels[30, 30])
    assert labels[30, 55] == 0


def test_cbdb_goes_around_when_a_way_exists():
    s = CbdbStrategy(OPEN, robot=ROBOT, cfg=CFG)
    v = view(OPEN, (1.0, 3.0), obstacles=[(5.0, 3.0)])
    ch = s.choose(v, (9.0, 3.0))
    assert ch.variant == "around" and math.isfinite(ch.cost_around) and ch.cost_around <= ch.cost_through
    labels, _ = blockages(OPEN.grid, np.array([[5.0, 3.0]]), CbdbConfig().r_block_m)
    assert np.all(ch.speed[labels > 0] == 0)  # the blockage is blocked
    path = plan_path(ch.speed, grid=OPEN.grid, goal_xy=(9.0, 3.0), start_xy=(1.0, 3.0), band=False).points_xy
    assert np.min(np.hypot(path[:, 0] - 5.0, path[:, 1] - 3.0)) >= 1.4  # around the 1.5 m blockage


def test_cbdb_goes_through_when_no_way_around():
    s = CbdbStrategy(CORRIDOR, robot=ROBOT, cfg=CFG)
    v = view(CORRIDOR, (1.0, 1.2), obstacles=[(5.0, 1.2)])
    ch = s.choose(v, (9.0, 1.2))
    assert ch.variant == "through" and ch.cost_around == math.inf and math.isfinite(ch.cost_through)
    path = plan_path(ch.speed, grid=CORRIDOR.grid, goal_xy=(9.0, 1.2), start_xy=(1.0, 1.2),
                     band=False).points_xy
    assert path[-1][0] == pytest.approx(9.0, abs=0.1)
    assert np.min(np.hypot(path[:, 0] - 5.0, path[:, 1] - 1.2)) >= 0.2 + ROBOT.radius_m  # past the person


def test_cbdb_velocity_map_uses_the_last_goal():
    s = CbdbStrategy(OPEN, robot=ROBOT, cfg=CFG)
    v = view(OPEN, (1.0, 3.0), obstacles=[(5.0, 3.0)])
    F0 = s.velocity_map(v)
    assert s.last_choice.variant == "unknown" and F0[30, 60] > 0  # no goal yet: passable
    d = s.goal(v, F0, force=False)
    assert d.goal_xy is not None
    s.velocity_map(v)
    assert s.last_choice.variant in ("around", "through", "none")
    with pytest.raises(ConfigError):
        CbdbConfig(through_speed_factor=0.0)


# --------------------------------------------------------------------------- dd
_l = np.ones((80, 100), dtype=bool)  # an L of 3 m wide corridors: along y = 0.1..3.1 m, up x = 6.9..9.9 m
_l[1:31, 1:99] = False
_l[1:79, 69:99] = False
L_CORRIDOR = build_offline_plan(grid_from_occ(_l, RES, "l_corridor"), robot=ROBOT)
INNER_CORNER = (6.9, 3.1)


def test_dd_path_is_shorter_than_mada_and_hugs_corners():
    plan, start, goal = L_CORRIDOR, (0.6, 1.6), (8.4, 7.4)
    v = view(plan, start)
    F_dd = DdStrategy(plan, robot=ROBOT, cfg=CFG).velocity_map(v)
    F_mada = MadaStrategy(plan, robot=ROBOT, cfg=CFG).velocity_map(v)
    assert set(np.unique(F_dd)) == {0.0, NEAR_WALL_SPEED, 1.0} and np.array_equal(F_dd > 0, plan.cspace_free)
    p_dd = plan_path(F_dd, grid=plan.grid, goal_xy=goal, start_xy=start, band=False).points_xy
    p_mada = plan_path(F_mada, grid=plan.grid, goal_xy=goal, start_xy=start, band=False).points_xy

    def length(p):
        return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))

    assert length(p_dd) < length(p_mada) - 0.5
    corner_dd = np.hypot(p_dd[:, 0] - INNER_CORNER[0], p_dd[:, 1] - INNER_CORNER[1]).min()
    corner_mada = np.hypot(p_mada[:, 0] - INNER_CORNER[0], p_mada[:, 1] - INNER_CORNER[1]).min()
    assert corner_dd < 0.6 < 1.0 < corner_mada  # dd grazes the inner corner, MADA keeps to the middle
    # FMM on the costmap = 8-connected Dijkstra up to discretisation
    D = dijkstra_distance_m(F_dd > 0, plan.grid.cells_from_points(np.array([goal]))[0], resolution_m=RES)
    s_rc = plan.grid.cells_from_points(np.array([start]))[0]
    assert abs(length(p_dd) - D[s_rc[0], s_rc[1]]) <= 0.1 * D[s_rc[0], s_rc[1]]
    # a visible person is lethal on the costmap (inflated as eq. (6))
    F_p = DdStrategy(plan, robot=ROBOT, cfg=CFG).velocity_map(view(plan, start, obstacles=[(4.0, 1.6)]))
    rc = plan.grid.cells_from_points(np.array([[4.0, 1.6], [4.45, 1.6], [4.6, 1.6]]))
    assert F_p[rc[0, 0], rc[0, 1]] == 0 and F_p[rc[1, 0], rc[1, 1]] == 0 and F_p[rc[2, 0], rc[2, 1]] == 1.0


def test_dijkstra_known_answer():
    free = np.ones((5, 5), dtype=bool)
    D = dijkstra_distance_m(free, (0, 0), resolution_m=1.0)
    assert D[4, 4] == pytest.approx(4 * math.sqrt(2)) and D[0, 4] == pytest.approx(4.0)
    free[1:5, 2] = False  # a wall: no corner cutting around its top end
    D = dijkstra_distance_m(free, (4, 0), resolution_m=1.0)
    assert D[4, 4] == pytest.approx(2 * (3 + math.sqrt(2)) + 2)  # over the wall, no diagonal past its end
    free[0, 2] = False
    assert dijkstra_distance_m(free, (4, 0), resolution_m=1.0)[4, 4] == math.inf
