"""The paper's path follower (Sec. 7.2.3, Alg. 4 destination selection, Alg. 5 velocities, Fig. 15)."""

from __future__ import annotations

import itertools
import math
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from common.errors import ConfigError
from common.follower.paper import PaperFollower, PaperFollowerConfig
from common.geometry import Pose2D
from common.grid import GridMap
from common.robot import RobotConfig

RES = 0.1
ROBOT = RobotConfig()


def make_plan(free: np.ndarray, res: float = RES) -> types.SimpleNamespace:
    grid = GridMap("t", free, ~free, res)
    padded = np.pad(free, 1, constant_values=False)
    d_so = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * res
    d_so[~free] = 0.0
    return types.SimpleNamespace(grid=grid, d_so_m=d_so, cspace_free=free & (d_so >= ROBOT.radius_m))


def polyline(*corners, step=RES):
    out = [np.asarray(corners[0], dtype=float)[None]]
    for a, b in itertools.pairwise(corners):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(math.ceil(np.hypot(*(b - a)) / step), 1)
        t = np.linspace(0, 1, n + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.vstack(out)


def dist_to_polyline(p, path):
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return float(np.min(np.hypot(*(a + t[:, None] * ab - p).T)))


def simulate(follower, plan, path, pose, *, dt=0.1, steps=600, obstacles=None):
    obstacles = np.zeros((0, 2)) if obstacles is None else obstacles
    v = w = 0.0
    x, y, th = pose
    trace = []
    for _ in range(steps):
        v, w = follower.command(pose=Pose2D(x, y, th), velocity=(v, w), path_xy=path,
                                obstacle_points_xy=obstacles, dt_s=dt)
        x += v * math.cos(th) * dt
        y += v * math.sin(th) * dt
        th += w * dt
        trace.append((x, y, v, w))
        if v == 0.0 and w == 0.0 and math.hypot(x - path[-1, 0], y - path[-1, 1]) <= 0.25:
            break
    return np.array(trace)


@pytest.fixture
def corridor():
    free = np.zeros((24, 80), dtype=bool)
    free[4:20, 1:79] = True  # 1.6 m wide, centre y = 1.2
    return make_plan(free)


@pytest.fixture
def l_corridor():
    free = np.zeros((64, 64), dtype=bool)
    free[4:20, 1:60] = True  # horizontal leg, centre y = 1.2
    free[4:62, 44:60] = True  # vertical leg, centre x = 5.2
    return make_plan(free)


def test_follows_a_straight_path_to_the_end(corridor):
    path = polyline((0.5, 1.2), (7.0, 1.2))
    f = PaperFollower(corridor, ROBOT, PaperFollowerConfig())
    tr = simulate(f, corridor, path, (0.5, 1.2, 0.0))
    assert math.hypot(tr[-1, 0] - 7.0, tr[-1, 1] - 1.2) <= 0.25
    assert tr[-1, 2] == 0.0 and tr[-1, 3] == 0.0
    assert np.abs(tr[:, 1] - 1.2).max() < 0.02
    assert tr[:, 2].max() > 0.5 * ROBOT.v_max_mps  # it did move briskly
    assert len(tr) < 300


def test_follows_an_l_path_inside_a_tube(l_corridor):
    path = polyline((0.8, 1.2), (5.2, 1.2), (5.2, 5.6))
    f = PaperFollower(l_corridor, ROBOT, PaperFollowerConfig())
    tr = simulate(f, l_corridor, path, (0.8, 1.2, 0.0))
    assert math.hypot(tr[-1, 0] - 5.2, tr[-1, 1] - 5.6) <= 0.25
    dev = np.array([dist_to_polyline(p, path) for p in tr[:, :2]])
    assert dev.max() < 0.4
    rc = l_corridor.grid.cells_from_points(tr[:, :2])
    assert np.all(l_corridor.cspace_free[rc[:, 0], rc[:, 1]])  # never closer than R to a wall


def test_slows_down_near_obstacles():
    free = np.ones((60, 60), dtype=bool)
    plan = make_plan(free)
    path = polyline((1.0, 3.0), (5.0, 3.0))
    pose = Pose2D(1.0, 3.0, 0.0)
    kw = dict(pose=pose, velocity=(0.3, 0.0), path_xy=path, dt_s=1.0)
    f = PaperFollower(plan, ROBOT, PaperFollowerConfig())
    v_free, _ = f.command(obstacle_points_xy=np.zeros((0, 2)), **kw)
    ratio_free = f.last_clearance
    v_near, _ = f.command(obstacle_points_xy=np.array([[1.5, 3.5]]), **kw)
    assert f.last_clearance < ratio_free
    assert v_near < v_free
    v_nearer, _ = f.command(obstacle_points_xy=np.array([[1.4, 3.3]]), **kw)
    assert v_nearer < v_near


def test_picks_a_closer_destination_when_an_obstacle_is_near_the_path():
    free = np.ones((60, 60), dtype=bool)
    plan = make_plan(free)
    path = polyline((1.0, 3.0), (5.0, 3.0))
    pose = Pose2D(1.0, 3.0, 0.0)
    f = PaperFollower(plan, ROBOT, PaperFollowerConfig())
    kw = dict(pose=pose, velocity=(0.0, 0.0), path_xy=path, dt_s=0.1)
    f.command(obstacle_points_xy=np.zeros((0, 2)), **kw)
    far = float(np.hypot(*(f.last_destination_xy - pose.xy)))
    assert far > 1.5  # open room: the destination is as far as the clearance allows
    f.command(obstacle_points_xy=np.array([[2.2, 3.3]]), **kw)
    near = float(np.hypot(*(f.last_destination_xy - pose.xy)))
    assert near < far
    assert near <= 1.2 + 1e-9
    assert near >= PaperFollowerConfig().min_lookahead_m - RES


def test_progress_is_monotonic_and_a_new_path_resets_it():
    free = np.ones((40, 60), dtype=bool)
    plan = make_plan(free)
    path = polyline((1.0, 1.0), (4.0, 1.0), (4.0, 1.6), (1.0, 1.6))  # a U: the end passes near the start
    f = PaperFollower(plan, ROBOT, PaperFollowerConfig(search_window_m=10.0))
    kw = dict(velocity=(0.0, 0.0), path_xy=path, obstacle_points_xy=np.zeros((0, 2)), dt_s=0.1)
    f.command(pose=Pose2D(3.0, 1.0, 0.0), **kw)
    assert f.progress_index == 20
    f.command(pose=Pose2D(1.2, 1.0, 0.0), **kw)  # pushed back near the start
    assert f.progress_index >= 20  # never backwards
    f.command(pose=Pose2D(1.6, 1.0, 0.0), **{**kw, "path_xy": path[::-1].copy()})
    assert f.progress_index == len(path) - 1 - 6  # new path: searched from its first point again
    f.reset()
    assert f.progress_index == 0


def test_stops_at_the_goal_and_turns_in_place_when_behind():
    free = np.ones((40, 60), dtype=bool)
    plan = make_plan(free)
    path = polyline((1.0, 1.0), (3.0, 1.0))
    f = PaperFollower(plan, ROBOT, PaperFollowerConfig())
    v, w = f.command(pose=Pose2D(2.9, 1.05, 0.0), velocity=(0.4, 0.5), path_xy=path,
                     obstacle_points_xy=np.zeros((0, 2)), dt_s=0.1)
    assert v == pytest.approx(0.4 - ROBOT.brake_mps2 * 0.1)
    assert w == pytest.approx(0.5 - ROBOT.alpha_rps2 * 0.1)
    v, w = f.command(pose=Pose2D(2.9, 1.05, 0.0), velocity=(0.1, 0.0), path_xy=path,
                     obstacle_points_xy=np.zeros((0, 2)), dt_s=0.1)
    assert v == 0.0 and w == 0.0
    f.reset()
    v, w = f.command(pose=Pose2D(1.0, 1.0, math.pi - 0.3), velocity=(0.3, 0.0), path_xy=path,
                     obstacle_points_xy=np.zeros((0, 2)), dt_s=0.1)
    assert v == pytest.approx(0.3 - ROBOT.brake_mps2 * 0.1)  # |dtheta| >= pi/2: v target 0
    assert w == pytest.approx(-ROBOT.alpha_rps2 * 0.1)  # turning clockwise towards +x, accel-limited
    v, w = f.command(pose=Pose2D(1.0, 1.0, 0.0), velocity=(0.0, 0.0), path_xy=np.zeros((0, 2)),
                     obstacle_points_xy=np.zeros((0, 2)), dt_s=0.1)
    assert (v, w) == (0.0, 0.0)


def test_config_validation():
    with pytest.raises(ConfigError):
        PaperFollowerConfig(min_lookahead_m=-1.0)
    with pytest.raises(ConfigError):
        PaperFollowerConfig(goal_tolerance_m=float("nan"))
    with pytest.raises(ConfigError):
        PaperFollowerConfig(clearance_saturation_m=0.0)
    assert PaperFollowerConfig(clearance_saturation_m=math.inf).clearance_saturation_m == math.inf


@settings(max_examples=150, deadline=None)
@given(
    x=st.floats(0.3, 5.7), y=st.floats(0.3, 3.7), yaw=st.floats(-4.0, 4.0),
    corners=st.lists(st.tuples(st.floats(0.3, 5.7), st.floats(0.3, 3.7)), min_size=1, max_size=5),
    obstacles=st.lists(st.tuples(st.floats(0.0, 6.0), st.floats(0.0, 4.0)), max_size=6),
    v_r=st.floats(0.0, 1.0), w_r=st.floats(-1.0, 1.0), dt=st.floats(0.01, 0.5),
    sat=st.sampled_from([1.0, math.inf]),
)
def test_commands_respect_the_kinodynamic_limits(x, y, yaw, corners, obstacles, v_r, w_r, dt, sat):
    free = np.ones((40, 60), dtype=bool)
    free[15:20, 20:30] = False
    plan = make_plan(free)
    robot = RobotConfig()
    v_r *= robot.v_max_mps
    w_r *= robot.w_max_rps
    path = polyline(*corners) if len(corners) > 1 else np.asarray(corners, dtype=float)
    f = PaperFollower(plan, robot, PaperFollowerConfig(clearance_saturation_m=sat))
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 2)
    for _ in range(2):  # also with state from a previous call
        v, w = f.command(pose=Pose2D(x, y, yaw), velocity=(v_r, w_r), path_xy=path,
                         obstacle_points_xy=obs, dt_s=dt)
        assert 0.0 <= v <= robot.v_max_mps
        assert abs(w) <= robot.w_max_rps
        assert v - v_r <= robot.accel_mps2 * dt + 1e-9
        assert v_r - v <= robot.brake_mps2 * dt + 1e-9
        assert abs(w - w_r) <= robot.alpha_rps2 * dt + 1e-9
        assert 0.0 <= f.last_clearance <= 1.0


def test_full_speed_beside_a_wall_at_the_wall_saturation_while_people_still_slow_it():
    # a 4 m hall (x < 4 m) opening into a 1.4 m corridor; the path runs along the middle (y = 2 m)
    free = np.zeros((42, 80), dtype=bool)
    free[1:41, 1:40] = True  # the hall
    free[14:28, 40:79] = True  # the corridor, 0.7 m from the path to either wall
    plan = make_plan(free)
    path = polyline((1.0, 2.05), (7.5, 2.05))
    kw = dict(pose=Pose2D(5.0, 2.05, 0.0), velocity=(0.5, 0.0), path_xy=path, dt_s=0.1)
    alike = PaperFollower(plan, ROBOT, PaperFollowerConfig(wall_saturation_m=None))
    walls = PaperFollower(plan, ROBOT, PaperFollowerConfig(wall_saturation_m=0.6))
    none = np.zeros((0, 2))
    for f in (alike, walls):  # progress along the path is monotonic, within a 2 m window: walk in
        for x in (2.5, 4.0):
            f.command(obstacle_points_xy=none, **{**kw, "pose": Pose2D(x, 2.05, 0.0)})
    alike.command(obstacle_points_xy=none, **kw)
    walls.command(obstacle_points_xy=none, **kw)
    assert alike.last_clearance == pytest.approx(0.7, abs=0.06)  # 0.7 m of the 1 m saturation
    assert walls.last_clearance == pytest.approx(1.0)  # 0.7 m of wall is more than 0.6 m: full speed
    # a person 0.4 m from the way ahead slows both alike: people are not scaled
    person = np.array([[5.6, 2.45]])
    alike.command(obstacle_points_xy=person, **kw)
    walls.command(obstacle_points_xy=person, **kw)
    assert walls.last_clearance < 0.6
    assert walls.last_clearance == pytest.approx(alike.last_clearance, abs=0.05)
    # the paper's formula (no saturation) ignores the wall saturation: finite, in [0, 1]
    paper = PaperFollower(plan, ROBOT, PaperFollowerConfig(clearance_saturation_m=math.inf))
    paper.command(obstacle_points_xy=none, **kw)
    assert 0.0 <= paper.last_clearance <= 1.0


def _heading_case(law: str, yaw: float, gain: float = 1.5, v_r: float = 0.3) -> tuple[float, float]:
    """One command on an open floor, the path straight ahead along x, the robot moving at v_r."""
    free = np.ones((60, 120), dtype=bool)
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    plan = make_plan(free)
    path = polyline((1.0, 3.0), (11.0, 3.0))
    f = PaperFollower(plan, ROBOT, PaperFollowerConfig(speed_law=law, turn_gain=gain))
    # v_r and w_r where the limits do not bind: v* and w* are Alg. 5's targets
    w_target = max(-ROBOT.w_max_rps, min(gain * ROBOT.w_max_rps * -yaw, ROBOT.w_max_rps))
    v, w = f.command(pose=Pose2D(1.0, 3.0, yaw), velocity=(v_r, w_target), path_xy=path,
                     obstacle_points_xy=np.zeros((0, 2)), dt_s=0.1)
    return v, w


def test_the_cosine_law_drives_at_the_speed_component_towards_the_destination():
    # x_dest is far ahead on the x axis: dtheta = -yaw (to within the destination's 3 cm offset)
    for yaw in (0.1, 0.3):  # the robot already at the target speed: the limits do not bind
        dtheta = -yaw
        w_expected = 1.5 * ROBOT.w_max_rps * dtheta
        v_cos = ROBOT.v_max_mps * math.cos(dtheta)
        v, w = _heading_case("cosine", yaw, v_r=v_cos)
        assert w == pytest.approx(w_expected, abs=0.02)
        assert v == pytest.approx(v_cos, abs=0.01)
        v_alg5 = ROBOT.v_max_mps * (1 - abs(w_expected) / ROBOT.w_max_rps)
        v5, w5 = _heading_case("alg5", yaw, v_r=v_alg5)
        assert w5 == pytest.approx(w, abs=1e-9)  # the same turn
        assert v5 == pytest.approx(v_alg5, abs=0.01)
        assert v > v5 + 0.02  # Alg. 5 line 5 slows the robot more for the same heading error


def test_the_cosine_law_turns_on_the_spot_while_the_turn_rate_saturates():
    # dtheta = 0.8 rad: 1.5 x w_max x 0.8 > w_max, the turn saturates -> no forward speed yet
    v, w = _heading_case("cosine", 0.8, gain=1.5)
    assert abs(w) == pytest.approx(ROBOT.w_max_rps)
    assert v == pytest.approx(0.3 - ROBOT.brake_mps2 * 0.1, abs=1e-9) or v == 0.0  # braking
    # the same heading error with the paper's gain 1 fits the turn rate: it drives on
    v1, w1 = _heading_case("cosine", 0.8, gain=1.0)
    assert abs(w1) < ROBOT.w_max_rps and v1 > 0.3


def test_the_follower_config_refuses_an_unknown_speed_law_and_a_bad_gain():
    with pytest.raises(ConfigError, match="speed_law"):
        PaperFollowerConfig(speed_law="fast")
    with pytest.raises(ConfigError, match="turn_gain"):
        PaperFollowerConfig(turn_gain=0.0)
