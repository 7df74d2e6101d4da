"""Moving people (paper Sec. 8.1.2): manoeuvres, speeds, static-obstacle checks, regions, placement."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from common.errors import ConfigError, ScenarioError
from common.geometry import wrap_angle_rad
from common.grid import GridMap
from common.robot import RobotConfig
from common.sim import SimConfig
from common.sim.collision import BlockedField, rects_hit_blocked
from common.sim.people import Crowd, Manoeuvre, person_speeds

ROBOT = RobotConfig()
RES = 0.1


def hall() -> GridMap:
    """10 x 8 m hall with border walls, a dividing wall with a door and some pillars."""
    occ = np.zeros((80, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 50] = True
    occ[35:45, 50] = False  # door at y in [3.5, 4.5]
    for r, c in [(20, 20), (60, 30), (20, 75), (55, 80)]:
        occ[r : r + 4, c : c + 4] = True
    return GridMap("hall", ~occ, occ, RES)


def crowd(grid, *, n=10, regions=(), speed="fast", seed=0, cfg=SimConfig(), start=(5.25, 0.5)):  # noqa: B008
    v, w = person_speeds(ROBOT, speed)
    return Crowd(BlockedField.from_grid(grid), regions=regions, n_people=n, v_mps=v, w_rps=w,
                 start_xy=np.array(start), cfg=cfg, rng=np.random.default_rng(seed))


def test_speeds_follow_the_paper():
    assert person_speeds(ROBOT, "slow") == (ROBOT.v_max_mps / 3, ROBOT.w_max_rps / 2)
    assert person_speeds(ROBOT, "fast") == (ROBOT.v_max_mps, ROBOT.w_max_rps)
    with pytest.raises(ConfigError):
        person_speeds(ROBOT, "medium")


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_people_never_enter_blocked_cells(seed):
    grid = hall()
    c = crowd(grid, n=25, seed=seed)
    rng = np.random.default_rng(seed + 1)
    field = c.field
    assert not rects_hit_blocked(field, c.rects()).any()
    for _ in range(300):
        c.step(rng)
        assert not rects_hit_blocked(field, c.rects()).any()


@pytest.mark.parametrize("speed", ["slow", "fast"])
def test_step_lengths_and_turn_rates_match_the_speed_class(speed):
    grid = hall()
    c = crowd(grid, n=20, speed=speed, seed=3)
    v, w = person_speeds(ROBOT, speed)
    dt = c.cfg.dt_s
    rng = np.random.default_rng(4)
    steps, turns = [], []
    for _ in range(200):
        before = c.pose.copy()
        c.step(rng)
        steps.append(np.hypot(*(c.pose[:, :2] - before[:, :2]).T))
        turns.append(np.abs(np.asarray(wrap_angle_rad(c.pose[:, 2] - before[:, 2]))))
    steps, turns = np.concatenate(steps), np.concatenate(turns)
    assert steps.max() <= v * dt + 1e-12
    assert turns.max() <= w * dt + 1e-12
    moving = steps > 1e-12
    assert moving.mean() > 0.3  # still is one of four manoeuvres
    # a straight step covers v dt, an arc's chord a little less
    assert np.all(steps[moving] >= v * dt * math.sin(w * dt / 2) / (w * dt / 2) - 1e-9)
    assert np.isclose(turns.max(), w * dt)


def test_manoeuvres_are_drawn_with_their_durations():
    cfg = SimConfig()
    c = crowd(hall(), n=120, seed=5)
    c.step(np.random.default_rng(6))
    kinds = np.bincount(c.kind, minlength=4)
    assert np.all(kinds > 15)  # all four, roughly equally likely
    spans = {Manoeuvre.STILL: cfg.still_s, Manoeuvre.STRAIGHT: cfg.straight_s,
             Manoeuvre.TURN_LEFT: cfg.turn_left_s, Manoeuvre.TURN_RIGHT: cfg.turn_right_s}
    for kind, (lo, hi) in spans.items():
        left = c.remaining_s[c.kind == kind] + cfg.dt_s  # one step has run
        assert np.all((left >= lo - 1e-9) & (left <= hi + 1e-9))


def test_placement_respects_free_space_start_distance_and_spacing():
    grid = hall()
    start = np.array([2.0, 2.0])
    c = crowd(grid, n=30, seed=7, start=start)
    assert c.pose.shape == (30, 3)
    assert not rects_hit_blocked(c.field, c.rects()).any()
    assert np.all(np.hypot(*(c.pose[:, :2] - start).T) >= 1.5)
    d = np.hypot(c.pose[:, None, 0] - c.pose[None, :, 0], c.pose[:, None, 1] - c.pose[None, :, 1])
    np.fill_diagonal(d, np.inf)
    assert d.min() >= math.hypot(0.5, 0.35) - 1e-9


def test_people_are_split_evenly_over_regions_and_start_inside():
    regions = (box(1.0, 1.0, 4.5, 7.0), box(5.5, 1.0, 9.0, 7.0))
    c = crowd(hall(), n=9, regions=regions, seed=8)
    assert np.bincount(c.region_of).tolist() == [5, 4]
    assert c.inside_regions().all()


def test_without_escapes_people_never_leave_their_region():
    regions = (box(1.0, 1.0, 4.0, 4.0), box(6.0, 4.0, 9.0, 7.0))
    cfg = SimConfig(region_escape_prob=0.0)
    c = crowd(hall(), n=12, regions=regions, seed=9, cfg=cfg)
    rng = np.random.default_rng(10)
    for _ in range(400):
        c.step(rng)
        assert c.inside_regions().all()


def test_people_mostly_stay_in_their_regions_but_some_escape():
    regions = (box(1.0, 1.0, 3.0, 3.0), box(6.0, 4.0, 8.0, 6.0))
    inside = []
    escaped = np.zeros(16, dtype=bool)
    for seed in range(3):
        c = crowd(hall(), n=16, regions=regions, seed=seed, speed="fast")
        rng = np.random.default_rng(100 + seed)
        for _ in range(600):
            c.step(rng)
            ok = c.inside_regions()
            inside.append(ok.mean())
            escaped |= ~ok
    assert np.mean(inside) >= 0.75  # ~0.9 measured
    assert escaped.any()  # region_escape_prob = 0.1 lets some out
    # with every escape accepted the people spread out much more
    c = crowd(hall(), n=16, regions=regions, seed=0, cfg=SimConfig(region_escape_prob=1.0))
    rng = np.random.default_rng(100)
    free_inside = []
    for _ in range(600):
        c.step(rng)
        free_inside.append(c.inside_regions().mean())
    assert np.mean(free_inside) < np.mean(inside)


def test_region_without_free_space_is_a_scenario_error():
    occ = np.ones((30, 30), dtype=bool)
    occ[1:-1, 1:15] = False
    grid = GridMap("half", ~occ, occ, RES)
    with pytest.raises(ScenarioError):
        crowd(grid, n=2, regions=(box(2.0, 0.5, 2.8, 2.5),), start=(0.5, 0.5))
    with pytest.raises(ScenarioError):
        crowd(grid, n=1, regions=(shapely.Point(0, 0),))


def test_no_people_is_fine():
    c = crowd(hall(), n=0)
    c.step(np.random.default_rng(0))
    assert c.rects().shape == (0, 5)


def test_nobody_gets_stuck():
    # regression: with forward-only walking a rectangle used to wedge itself against a corner
    c = crowd(hall(), n=20, speed="fast", seed=3)
    rng = np.random.default_rng(4)
    moved = np.zeros((2, 20), dtype=bool)
    for i in range(1200):  # two 60 s windows
        before = c.pose[:, :2].copy()
        c.step(rng)
        moved[i // 600] |= np.hypot(*(c.pose[:, :2] - before).T) > 1e-9
    assert moved.all()
