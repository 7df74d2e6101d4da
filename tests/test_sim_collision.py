"""Footprint tests: robot disc vs walls and people, person rectangles vs blocked cells."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.geometry import Pose2D
from common.grid import GridMap
from common.robot import RobotConfig
from common.sim import Simulator
from common.sim.collision import (
    BlockedField,
    disc_hits_blocked,
    disc_rect_clearance_m,
    point_rect_distance_m,
    rects_hit_blocked,
)

RES = 0.1
R = 0.2


def room_with_block() -> GridMap:
    """4 x 4 m room (walls on the border ring) with a block at cells rows 20-24, cols 20-24."""
    occ = np.zeros((40, 40), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[20:25, 20:25] = True  # x, y in [2.0, 2.5]
    return GridMap("block", ~occ, occ, RES)


FIELD = BlockedField.from_grid(room_with_block())


def test_disc_touching_a_wall():
    # the left wall's inner face is at x = 0.1
    assert disc_hits_blocked(FIELD, np.array([0.1 + R - 0.005, 1.0]), R)
    assert not disc_hits_blocked(FIELD, np.array([0.1 + R + 0.005, 1.0]), R)
    # block face at x = 2.0
    assert disc_hits_blocked(FIELD, np.array([2.0 - R + 0.001, 2.2]), R)
    assert not disc_hits_blocked(FIELD, np.array([2.0 - R - 0.001, 2.2]), R)


def test_disc_near_a_corner_uses_the_exact_square_distance():
    # block corner at (2.5, 2.5): diagonal distance decides, not the bounding box
    d = R / math.sqrt(2.0)
    assert disc_hits_blocked(FIELD, np.array([2.5 + 0.95 * d, 2.5 + 0.95 * d]), R)
    assert not disc_hits_blocked(FIELD, np.array([2.5 + 1.05 * d, 2.5 + 1.05 * d]), R)


def test_disc_outside_the_grid_is_a_collision():
    assert disc_hits_blocked(FIELD, np.array([-1.0, 1.0]), R)


def test_point_rect_distance_known_values():
    rects = np.array([
        [0.0, 0.0, 0.0, 0.5, 0.35],
        [0.0, 0.0, math.pi / 2, 0.5, 0.35],
        [3.0, 4.0, 0.3, 0.5, 0.35],
    ])
    d = point_rect_distance_m(np.array([1.0, 0.0]), rects)
    assert np.allclose(d[:2], [0.75, 1.0 - 0.175])
    assert point_rect_distance_m(np.array([3.0, 4.0]), rects)[2] == 0.0
    corner = point_rect_distance_m(np.array([1.25, 1.175]), rects[:1])[0]
    assert math.isclose(corner, math.hypot(1.0, 1.0))
    gaps = disc_rect_clearance_m(np.array([1.0, 0.0]), R, rects)
    assert np.allclose(gaps[:2], [0.55, 0.625])


def _rect_hits_by_sampling(grid: GridMap, rect: np.ndarray, n: int = 60) -> bool:
    """Dense sampling of the rectangle's interior (shrunk by a hair) against blocked cells."""
    x, y, yaw, length, width = rect
    u = np.linspace(-0.5, 0.5, n) * length * 0.999
    v = np.linspace(-0.5, 0.5, n) * width * 0.999
    uu, vv = np.meshgrid(u, v)
    px = x + math.cos(yaw) * uu - math.sin(yaw) * vv
    py = y + math.sin(yaw) * uu + math.cos(yaw) * vv
    rc = grid.cells_from_points(np.stack([px.ravel(), py.ravel()], axis=1))
    inside = grid.contains_cells(rc)
    if not inside.all():
        return True
    return bool(grid.blocked[rc[:, 0], rc[:, 1]].any())


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(0.0, 4.0),
    y=st.floats(0.0, 4.0),
    yaw=st.floats(-math.pi, math.pi),
)
def test_rect_vs_blocked_matches_dense_sampling(x, y, yaw):
    rect = np.array([x, y, yaw, 0.5, 0.35])
    exact = bool(rects_hit_blocked(FIELD, rect[None, :])[0])
    sampled = _rect_hits_by_sampling(FIELD.grid, rect)
    if sampled:
        assert exact  # sampling finds only true overlaps
    if exact and not sampled:
        # a sliver the sampling missed: shifting the rectangle a little towards overlap confirms it
        grown = np.array([x, y, yaw, 0.52, 0.37])
        assert _rect_hits_by_sampling(FIELD.grid, grown)


def test_rects_hit_blocked_known_answers():
    rects = np.array([
        [1.0, 1.0, 0.0, 0.5, 0.35],  # open floor
        [0.36, 1.0, 0.0, 0.5, 0.35],  # rear face at 0.11: clear of the wall face at 0.1
        [0.34, 1.0, 0.0, 0.5, 0.35],  # rear face at 0.09: in the wall
        [1.0, 0.29, math.pi / 2, 0.5, 0.35],  # turned: half-length 0.25 along y reaches 0.04
        [2.25, 2.25, 0.3, 0.5, 0.35],  # on the block
        [2.0 - 0.27, 2.25, math.pi / 4, 0.5, 0.35],  # diagonal, corner at 2.0 - 0.27 + 0.30 > 2.0
        [2.0 - 0.32, 2.25, math.pi / 4, 0.5, 0.35],  # diagonal, corner at 1.98: clear
    ])
    assert rects_hit_blocked(FIELD, rects).tolist() == [False, False, True, True, True, True, False]


def test_simulator_reports_wall_and_person_collisions():
    grid = room_with_block()
    sim = Simulator(grid, robot=RobotConfig(radius_m=R), start=Pose2D(1.0, 1.0, math.pi), seed=0)
    assert sim.collision() is None
    assert sim.person_clearance_m() == math.inf
    for _ in range(60):  # drive into the left wall (face at x = 0.1)
        sim.step(0.5, 0.0)
        if sim.collision() is not None:
            break
    assert sim.collision() == "wall"
    assert sim.robot_pose.x_m < 0.1 + R
    assert sim.robot_pose.x_m > 0.1 + R - 0.06  # detected within the step that touched


def test_simulator_reports_person_collision_and_clearance():
    grid = room_with_block()
    sim = Simulator(grid, robot=RobotConfig(radius_m=R), start=Pose2D(1.0, 1.0, 0.0), n_people=1, seed=0)
    person = sim.people()[0]
    assert math.hypot(person[0] - 1.0, person[1] - 1.0) >= 1.5
    # put the person 0.5 m ahead of the robot, facing it end-on: near face at 1.25
    sim.crowd.pose[0] = [1.5, 1.0, 0.0]
    assert math.isclose(sim.person_clearance_m(), 0.25 - R)
    assert sim.collision() is None
    sim.crowd.pose[0] = [1.0 + R + 0.25 - 0.01, 1.0, 0.0]
    assert sim.collision() == "person"
    assert sim.person_clearance_m() == 0.0
