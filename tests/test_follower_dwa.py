"""DWA follower (Fox et al. 1997; the paper's comparator of Sec. 8.3.2, 8.4) on hand-built grids."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_offline_support import grid_from_occ

from common.errors import ConfigError
from common.follower import Follower, make_follower
from common.follower.dwa import DwaConfig, DwaFollower
from common.geometry import Pose2D
from common.offline.distance import static_distance_m
from common.robot import RobotConfig
from common.sim.collision import BlockedField, discs_hit_blocked

ROBOT = RobotConfig()
DT = 0.1


def open_plan(h: int = 60, w: int = 120):
    """A 12 m x 6 m room with walls on the border."""
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    grid = grid_from_occ(occ, 0.1, "open")
    d_so = static_distance_m(grid)
    return types.SimpleNamespace(grid=grid, d_so_m=d_so, cspace_free=d_so >= ROBOT.radius_m)


PLAN = open_plan()
STRAIGHT = np.stack([np.linspace(1.0, 11.0, 101), np.full(101, 3.0)], axis=1)  # y = 3 m, left to right


def test_registered_as_dwa():
    f = make_follower("dwa", plan=PLAN, robot=ROBOT)
    assert isinstance(f, DwaFollower) and isinstance(f, Follower)
    cfg = DwaConfig(n_v=5)
    assert make_follower("dwa", plan=PLAN, robot=ROBOT, cfg=cfg)._cfg is cfg


@pytest.mark.parametrize("field,value", [("n_v", 1), ("horizon_s", 0.0), ("w_speed", -1.0), ("step_s", 5.0)])
def test_config_validation(field, value):
    with pytest.raises(ConfigError):
        DwaConfig(**{field: value})


def test_drives_along_a_straight_free_path():
    f = DwaFollower(PLAN, ROBOT)
    pose, vel = Pose2D(1.0, 3.0, 0.0), (0.0, 0.0)
    for _ in range(60):  # 6 s
        v, w = f.command(pose=pose, velocity=vel, path_xy=STRAIGHT, obstacle_points_xy=np.zeros((0, 2)),
                         dt_s=DT)
        th = pose.yaw_rad + w * DT
        pose = Pose2D(pose.x_m + v * DT * math.cos(th), pose.y_m + v * DT * math.sin(th), th)
        vel = (v, w)
    assert abs(pose.y_m - 3.0) < 0.05 and abs(pose.yaw_rad) < 0.05
    assert pose.x_m > 1.0 + 0.8 * ROBOT.v_max_mps * 6.0 - 0.5  # about full speed after the ramp
    assert vel[0] == pytest.approx(ROBOT.v_max_mps)


def drive(f, pose, path, steps, obstacle=None):
    obstacle = np.zeros((0, 2)) if obstacle is None else obstacle
    vel, track = (0.0, 0.0), [(pose.x_m, pose.y_m)]
    for _ in range(steps):
        v, w = f.command(pose=pose, velocity=vel, path_xy=path, obstacle_points_xy=obstacle, dt_s=DT)
        th = pose.yaw_rad + w * DT
        pose = Pose2D(pose.x_m + v * DT * math.cos(th), pose.y_m + v * DT * math.sin(th), th)
        vel = (v, w)
        track.append((pose.x_m, pose.y_m))
    return pose, np.array(track)


def simulate(f, pose, obstacle, steps):
    return drive(f, pose, STRAIGHT, steps, obstacle)


@pytest.mark.parametrize("offset_m", [0.0, 0.1, -0.1])
def test_goes_around_an_obstacle_on_the_path(offset_m):
    """A 0.2 m person on the path (on it or beside it): DWA turns away, passes it, never touches it."""
    ang = np.linspace(-math.pi, math.pi, 24, endpoint=False)
    centre = np.array([5.0, 3.0 + offset_m])
    obstacle = centre + 0.2 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pose, track = simulate(DwaFollower(PLAN, ROBOT), Pose2D(2.0, 3.0, 0.0), obstacle, 250)
    d = np.min(np.hypot(track[:, None, 0] - obstacle[None, :, 0], track[:, None, 1] - obstacle[None, :, 1]))
    assert d >= ROBOT.radius_m  # never a collision
    assert pose.x_m > 10.0  # passed it and reached the end of the path
    beside = track[np.abs(track[:, 0] - 5.0) < 0.1]
    assert beside.size and np.all(np.abs(beside[:, 1] - centre[1]) > 0.4)  # it went around
    if offset_m:
        assert np.all(np.sign(beside[:, 1] - centre[1]) == -np.sign(offset_m))  # on the free side


def test_turns_when_straight_arcs_hit():
    f = DwaFollower(PLAN, ROBOT)
    obstacle = np.array([[3.6 + 0.05 * k, 3.1 + dy] for k in range(3) for dy in (-0.1, 0.0, 0.1)])
    pose = Pose2D(3.0, 3.0, 0.0)
    v, w = f.command(pose=pose, velocity=(0.3, 0.0), path_xy=STRAIGHT, obstacle_points_xy=obstacle, dt_s=DT)
    assert w < -0.05  # turns right, away from the obstacle on the left of the path
    pts, _ = f.arcs(pose, np.array([v]), np.array([w]))
    d = np.min(np.hypot(pts[0, :, None, 0] - obstacle[None, :, 0], pts[0, :, None, 1] - obstacle[None, :, 1]))
    assert d >= ROBOT.radius_m


def test_brakes_when_boxed_in():
    f = DwaFollower(PLAN, ROBOT)
    ang = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    ring = np.stack([3.0 + 0.3 * np.cos(ang), 3.0 + 0.3 * np.sin(ang)], axis=1)  # 0.3 m < R + margin + motion
    v, w = f.command(pose=Pose2D(3.0, 3.0, 0.0), velocity=(0.4, 1.0), path_xy=STRAIGHT,
                     obstacle_points_xy=ring, dt_s=DT)
    lo = DwaFollower(PLAN, ROBOT).window(0.4, 1.0, DT)
    assert v == pytest.approx(lo[0]) and w == pytest.approx(lo[2])  # strongest braking within limits


def test_stops_at_the_end_of_the_path_and_on_empty_paths():
    f = DwaFollower(PLAN, ROBOT)
    v, w = f.command(pose=Pose2D(11.0, 3.1, 0.0), velocity=(0.5, 0.5), path_xy=STRAIGHT,
                     obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
    assert v == pytest.approx(0.5 - ROBOT.brake_mps2 * DT) and w == pytest.approx(0.5 - ROBOT.alpha_rps2 * DT)
    v, w = f.command(pose=Pose2D(5.0, 3.0, 0.0), velocity=(0.05, 0.0), path_xy=np.zeros((0, 2)),
                     obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
    assert (v, w) == (0.0, 0.0)


def test_walls_reject_arcs():
    """A robot facing a wall 0.35 m away at full speed must not keep driving into it."""
    f = DwaFollower(PLAN, ROBOT)
    pose = Pose2D(11.45, 3.0, 0.0)  # wall at x = 11.9 m (column 119)
    path = np.array([[11.45, 3.0], [11.8, 3.0], [11.8, 3.2]])
    v, w = f.command(pose=pose, velocity=(0.5, 0.0), path_xy=path, obstacle_points_xy=np.zeros((0, 2)),
                     dt_s=DT)
    pts, _ = f.arcs(pose, np.array([v]), np.array([w]))
    assert np.all(f.clearance(pts[0], None) >= 0) or v == pytest.approx(f.window(0.5, 0.0, DT)[0])


@settings(max_examples=40, deadline=None)
@given(
    v_r=st.floats(0.0, 0.5),
    w_r=st.floats(-1.5, 1.5),
    yaw=st.floats(-math.pi, math.pi),
    obs=st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), min_size=0, max_size=8),
)
def test_window_and_collision_invariants(v_r, w_r, yaw, obs):
    f = DwaFollower(PLAN, ROBOT)
    pose = Pose2D(5.0, 3.0, yaw)
    pts = np.array([[5.0 + dx, 3.0 + dy] for dx, dy in obs]).reshape(-1, 2)
    pts = pts[np.hypot(pts[:, 0] - 5.0, pts[:, 1] - 3.0) > ROBOT.radius_m + 0.06]  # the start is clear
    v, w = f.command(pose=pose, velocity=(v_r, w_r), path_xy=STRAIGHT, obstacle_points_xy=pts, dt_s=DT)
    rb = ROBOT
    assert max(0.0, v_r - rb.brake_mps2 * DT) - 1e-9 <= v
    assert v <= min(rb.v_max_mps, v_r + rb.accel_mps2 * DT) + 1e-9
    assert max(-rb.w_max_rps, w_r - rb.alpha_rps2 * DT) - 1e-9 <= w
    assert w <= min(rb.w_max_rps, w_r + rb.alpha_rps2 * DT) + 1e-9
    if f.last_admissible > 0:
        arc, _ = f.arcs(pose, np.array([v]), np.array([w]))
        if pts.shape[0]:
            d = np.hypot(arc[0, :, None, 0] - pts[None, :, 0], arc[0, :, None, 1] - pts[None, :, 1])
            assert d.min() >= ROBOT.radius_m
        assert np.all(f.clearance(arc[0], None) >= 0)


# -- walls: corners, doors, and the margin never traded for a person's ----------------------------
RES = 0.05


def _plan(occ):
    grid = grid_from_occ(occ, RES, "walls")
    d_so = static_distance_m(grid)
    return types.SimpleNamespace(grid=grid, d_so_m=d_so, cspace_free=d_so >= ROBOT.radius_m + 0.1)


def _touches_a_wall(grid, pts) -> bool:
    """The simulator's own collision test: does the robot disc at any of ``pts`` overlap a wall?"""
    return bool(discs_hit_blocked(BlockedField.from_grid(grid), pts, ROBOT.radius_m).any())


def test_a_path_round_a_corner_is_followed_without_cutting_it():
    """An L-shaped corridor 0.8 m wide: the carrot stays in sight, so the robot turns the corner."""
    occ = np.ones((80, 80), dtype=bool)  # 4 m x 4 m of wall
    occ[10:26, 10:70] = False  # the east-west leg, y in [0.5, 1.3)
    occ[10:70, 54:70] = False  # the north leg, x in [2.7, 3.5)
    plan = _plan(occ)
    path = np.concatenate([np.stack([np.linspace(0.9, 3.1, 45), np.full(45, 0.9)], axis=1),
                           np.stack([np.full(45, 3.1), np.linspace(0.95, 3.2, 45)], axis=1)])
    f = DwaFollower(plan, ROBOT)
    pose, track = drive(f, Pose2D(0.9, 0.9, 0.0), path, 300)
    assert not _touches_a_wall(plan.grid, track)
    assert pose.y_m > 2.8  # went round the corner and up the north leg


def test_a_door_barely_wider_than_the_robot_is_passed():
    """A wall with a 0.6 m door (the FMM path's clearance R + 0.1 m at its centre): no freezing."""
    occ = np.zeros((60, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 50] = True
    occ[24:36, 50] = False  # the door, y in [1.2, 1.8)
    plan = _plan(occ)
    path = np.stack([np.linspace(0.6, 4.4, 77), np.full(77, 1.5)], axis=1)
    f = DwaFollower(plan, ROBOT)
    pose, track = drive(f, Pose2D(0.6, 1.35, 0.3), path, 200)  # off the centre line, turned
    assert not _touches_a_wall(plan.grid, track)
    assert pose.x_m > 4.0


def test_a_person_in_the_margin_does_not_open_the_walls():
    """A person inside the people margin relaxes that bound only: no arc is admitted into a wall."""
    occ = np.zeros((60, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    plan = _plan(occ)
    f = DwaFollower(plan, ROBOT)
    path = np.stack([np.linspace(2.0, 4.0, 41), np.full(41, 0.35)], axis=1)
    for yaw in (-0.4, -0.2, 0.0):
        pose = Pose2D(2.0, 0.35, yaw)  # 0.3 m from the south wall's surface
        person = np.array([[1.95, 0.58], [2.0, 0.59], [2.05, 0.58]])  # ~0.23 m: inside R + margin
        v, w = f.command(pose=pose, velocity=(0.2, 0.0), path_xy=path, obstacle_points_xy=person, dt_s=DT)
        assert f.last_admissible > 0
        arc, _ = f.arcs(pose, np.array([v]), np.array([w]))
        assert not _touches_a_wall(plan.grid, arc[0])


def test_the_small_scenario_mission_that_scraped_a_wall_no_longer_does():
    """Regression: mada + DWA on `small`, seed 1, hit a wall at t = 98.1 s (cell-centre wall check,
    corner cut towards a carrot behind the corner). Since: no wall contact, monitoring goes on."""
    from common.mission.config import MissionConfig
    from common.mission.runner import run_mission

    res = run_mission(MissionConfig(map="small", strategy="mada", follower="dwa", obstacles=25, seed=1,
                                    max_time_s=110.0))
    s = res.summary
    assert s["collision_with"] != "wall"
    # monitoring goes on: a third of the map in 110 s (0.42 since issue 16's goals changed the route)
    assert s["end_reason"] in ("timeout", "complete") and s["monitored_ratio"] > 0.33
