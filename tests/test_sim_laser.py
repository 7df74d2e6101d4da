"""Simulated laser: known answers in a square room, people, grid edges, rotated maps, and properties."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.geometry import Pose2D
from common.grid import GridMap
from common.robot import RobotConfig
from common.sim import SimConfig, Simulator
from common.sim.collision import BlockedField
from common.sim.laser import LaserModel, StaticCaster, beam_rect_ranges_m, ray_rect_ranges_m

RES = 0.1


def room(n: int = 41, *, res: float = RES, origin=(0.0, 0.0), yaw: float = 0.0) -> GridMap:
    """An n x n grid whose border ring of cells is occupied: inner faces at res and (n-1)*res."""
    occ = np.zeros((n, n), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return GridMap("room", ~occ, occ, res, origin, yaw)


def box_ranges(x: float, y: float, angles: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Exact distance from (x, y) to the inside of the box [lo, hi]^2 along each angle."""
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (hi - x) / c, np.where(c < 0, (lo - x) / c, np.inf))
        ty = np.where(s > 0, (hi - y) / s, np.where(s < 0, (lo - y) / s, np.inf))
    return np.minimum(tx, ty)


def make_sim(grid: GridMap, pose: Pose2D, cfg: SimConfig = SimConfig()) -> Simulator:  # noqa: B008
    return Simulator(grid, robot=RobotConfig(), start=pose, seed=0, cfg=cfg)


def test_empty_room_ranges_equal_wall_distances():
    sim = make_sim(room(), Pose2D(2.05, 2.05, 0.0))
    scan = sim.scan()
    assert scan.beam_count == 720 and scan.ranges_m.dtype == np.float32
    assert math.isclose(scan.angle_min_rad, -math.pi) and scan.covers_full_circle()
    expected = box_ranges(2.05, 2.05, scan.beam_angles_rad(), 0.1, 4.0)
    assert np.all(np.abs(scan.ranges_m - expected) <= 0.5 * RES)
    assert np.all(np.abs(scan.ranges_m - expected) <= 0.05 * RES)  # the refinement does better


def test_off_centre_rotated_robot_in_room():
    pose = Pose2D(0.73, 3.1, 2.2)
    sim = make_sim(room(), pose)
    scan = sim.scan()
    expected = box_ranges(pose.x_m, pose.y_m, scan.beam_angles_rad() + pose.yaw_rad, 0.1, 4.0)
    assert np.max(np.abs(scan.ranges_m - expected)) <= 0.5 * RES
    # hit points lie on the walls
    pts = scan.hit_points_xy(pose)
    on_wall = np.minimum(np.abs(pts - 0.1), np.abs(pts - 4.0)).min(axis=1)
    assert np.all(on_wall <= 0.5 * RES)


def test_rotated_and_shifted_map_frame():
    yaw, origin = 0.4, (3.0, -2.0)
    grid = room(origin=origin, yaw=yaw)
    centre_g = np.array([[20.5 * RES, 12.5 * RES]])  # grid-frame metres of an inner point
    c, s = math.cos(yaw), math.sin(yaw)
    x = origin[0] + c * centre_g[0, 0] - s * centre_g[0, 1]
    y = origin[1] + s * centre_g[0, 0] + c * centre_g[0, 1]
    pose = Pose2D(x, y, 1.0)
    scan = make_sim(grid, pose).scan()
    angles_in_grid = scan.beam_angles_rad() + pose.yaw_rad - yaw
    expected = box_ranges(centre_g[0, 0], centre_g[0, 1], angles_in_grid, 0.1, 4.0)
    assert np.max(np.abs(scan.ranges_m - expected)) <= 0.5 * RES


def test_rays_stop_at_the_grid_edge():
    free = np.ones((30, 50), dtype=bool)
    grid = GridMap("open", free, ~free, RES)
    pose = Pose2D(1.234, 2.0, 0.0)
    scan = make_sim(grid, pose).scan()
    angles = scan.beam_angles_rad()
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (5.0 - pose.x_m) / c, np.where(c < 0, -pose.x_m / c, np.inf))
        ty = np.where(s > 0, (3.0 - pose.y_m) / s, np.where(s < 0, -pose.y_m / s, np.inf))
    assert np.max(np.abs(scan.ranges_m - np.minimum(tx, ty))) <= 0.5 * RES


def test_beyond_range_max_is_no_return():
    cfg = SimConfig(laser_range_max_m=1.0)
    scan = make_sim(room(), Pose2D(2.05, 2.05, 0.0), cfg).scan()
    assert np.all(np.isposinf(scan.ranges_m))
    assert not scan.valid_mask().any()
    # near a wall the forward beam returns, the backward one does not
    scan = make_sim(room(), Pose2D(3.5, 2.05, 0.0), cfg).scan()
    assert math.isclose(float(scan.ranges_m[360]), 0.5, abs_tol=0.5 * RES)
    assert np.isposinf(scan.ranges_m[0])


def test_person_in_front_shortens_forward_beams_to_its_near_face():
    pose = Pose2D(2.05, 2.05, 0.0)
    field = BlockedField.from_grid(room())
    laser = LaserModel(field, SimConfig())
    person = np.array([[3.05, 2.05, 0.0, 0.5, 0.35]])  # 1 m ahead, length along x
    r = laser.ranges_m(pose, person)
    angles = laser.angles_rad
    assert math.isclose(r[360], 0.75, abs_tol=1e-9)  # beam 360 points forward: near face at 1 - 0.25
    # beams that meet the near face: range = 0.75 / cos(a)
    meets = np.abs(0.75 * np.tan(angles)) < 0.175 - 1e-6
    meets &= np.abs(angles) < math.pi / 2
    assert meets.sum() >= 5
    assert np.allclose(r[meets], 0.75 / np.cos(angles[meets]), atol=1e-9)
    # the other beams still see the walls
    walls = box_ranges(2.05, 2.05, angles, 0.1, 4.0)
    far = np.abs(angles) > 0.3
    assert np.max(np.abs(r[far] - walls[far])) <= 0.5 * RES
    # turned by 90 deg the person shows its long side: near face at 1 - 0.175
    r90 = laser.ranges_m(pose, np.array([[3.05, 2.05, math.pi / 2, 0.5, 0.35]]))
    assert math.isclose(r90[360], 0.825, abs_tol=1e-9)


def test_person_behind_a_wall_is_hidden_and_scan_is_stamped():
    occ = np.zeros((41, 41), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 25] = True  # a wall at x in [2.5, 2.6]
    grid = GridMap("split", ~occ, occ, RES)
    sim = Simulator(grid, robot=RobotConfig(), start=Pose2D(1.05, 2.05, 0.0), seed=0)
    field = BlockedField.from_grid(grid)
    r = LaserModel(field, SimConfig()).ranges_m(sim.robot_pose, np.array([[3.5, 2.05, 0.0, 0.5, 0.35]]))
    assert math.isclose(r[360], 1.45, abs_tol=0.5 * RES)
    for _ in range(7):
        sim.step(0.0, 0.0)
    scan = sim.scan()
    assert scan.stamp_s == sim.time_s
    assert math.isclose(scan.stamp_s, 0.7)


def _exact_reference_cells(grid: GridMap, origin_g, dirs_g):
    """First entry of each ray into a blocked square or the outside of the grid: a slab test
    against every blocked square, [rays x squares]."""
    rc = np.argwhere(grid.blocked).astype(np.float64)
    h, w = grid.shape
    ux = np.where(np.abs(dirs_g[:, 0:1]) < 1e-12, 1e-12, dirs_g[:, 0:1])
    uy = np.where(np.abs(dirs_g[:, 1:2]) < 1e-12, 1e-12, dirs_g[:, 1:2])
    ax, bx = (rc[None, :, 1] - origin_g[0]) / ux, (rc[None, :, 1] + 1 - origin_g[0]) / ux
    ay, by = (rc[None, :, 0] - origin_g[1]) / uy, (rc[None, :, 0] + 1 - origin_g[1]) / uy
    t_near = np.maximum(np.minimum(ax, bx), np.minimum(ay, by))
    t_far = np.minimum(np.maximum(ax, bx), np.maximum(ay, by))
    t_sq = np.where((t_far > t_near) & (t_far > 0), np.maximum(t_near, 0), np.inf).min(axis=1, initial=np.inf)
    with np.errstate(divide="ignore"):
        tx = np.where(ux[:, 0] > 0, (w - origin_g[0]) / ux[:, 0], -origin_g[0] / ux[:, 0])
        ty = np.where(uy[:, 0] > 0, (h - origin_g[1]) / uy[:, 0], -origin_g[1] / uy[:, 0])
    return np.minimum(t_sq, np.minimum(np.abs(tx), np.abs(ty)))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_blocks=st.integers(0, 40), axis_beams=st.booleans())
def test_ray_casting_is_exact_against_cell_squares(seed, n_blocks, axis_beams):
    rng = np.random.default_rng(seed)
    occ = np.zeros((40, 60), dtype=bool)
    for _ in range(n_blocks):
        r, c = rng.integers(0, 40), rng.integers(0, 60)
        occ[r : r + rng.integers(1, 6), c : c + rng.integers(1, 6)] = True
    free_cells = np.argwhere(~occ)
    if free_cells.size == 0:
        return
    grid = GridMap("random", ~occ, occ, 0.05)
    caster = StaticCaster(BlockedField.from_grid(grid))
    cell = free_cells[rng.integers(0, len(free_cells))]
    origin = np.array([cell[1] + rng.random(), cell[0] + rng.random()])
    if axis_beams:  # beams along the grid axes from a cell corner or centre: the degenerate cases
        origin = np.floor(origin) + rng.choice([0.0, 0.5])
        a = np.arange(4) * (math.pi / 2)
    else:
        a = rng.uniform(-math.pi, math.pi, size=240)
    dirs = np.stack([np.cos(a), np.sin(a)], axis=1)
    got = caster.cast_cells(origin, dirs, 200.0)
    ref = _exact_reference_cells(grid, origin, dirs)
    assert np.all(np.isfinite(got))  # the grid edge stops every ray within 200 cells
    assert np.allclose(got, ref, atol=1e-4)


def test_range_max_cuts_long_beams():
    free = np.ones((20, 400), dtype=bool)
    caster = StaticCaster(BlockedField.from_grid(GridMap("long", free, ~free, 0.05)))
    dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    got = caster.cast_cells(np.array([10.5, 10.5]), dirs, 100.0)
    assert np.isposinf(got[0])  # 389.5 cells of free space > 100
    assert np.allclose(got[1:], [10.5, 9.5])


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 12),
    yaw=st.floats(-math.pi, math.pi),
    beams=st.sampled_from([720, 360, 100]),
    fov=st.sampled_from([2 * math.pi, math.pi]),
)
def test_windowed_people_test_matches_all_pairs(seed, n, yaw, beams, fov):
    rng = np.random.default_rng(seed)
    rects = np.column_stack([
        rng.uniform(-4, 4, n), rng.uniform(-4, 4, n), rng.uniform(-math.pi, math.pi, n),
        rng.uniform(0.2, 1.0, n), rng.uniform(0.2, 0.6, n),
    ])
    origin = rng.uniform(-1, 1, 2)
    angle_min = -fov / 2
    inc = fov / beams
    a = yaw + angle_min + inc * np.arange(beams)
    ref = ray_rect_ranges_m(origin, np.stack([np.cos(a), np.sin(a)], axis=1), rects)
    got = beam_rect_ranges_m(origin, yaw, rects, angle_min_rad=angle_min, increment_rad=inc, beams=beams)
    assert np.array_equal(np.isinf(ref), np.isinf(got))
    fin = np.isfinite(ref)
    assert np.allclose(got[fin], ref[fin], atol=1e-9)
