"""The people-aware safety layer (common/follower/people_safety.py): prediction and evasion, known answers."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_offline_support import grid_from_occ

from common.errors import ConfigError
from common.follower.people_safety import SafetyLayer, SafetyLayerConfig, TrackedPeople, predict_people
from common.geometry import Pose2D
from common.offline.distance import static_distance_m
from common.robot import RobotConfig
from common.sim.collision import BlockedField, disc_rect_clearance_m, discs_hit_blocked
from common.sim.kinematics import integrate_arc, limit_command

ROBOT = RobotConfig()
DT = 0.1
PERSON = (0.5, 0.35)  # the simulated person's rectangle, m


def room(h: int = 60, w: int = 120, *, wall_row: int | None = None):
    """A 12 m x 6 m room (0.1 m cells) with walls on the border (and a wall along row ``wall_row``)."""
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    if wall_row is not None:
        occ[: wall_row + 1, :] = True
    grid = grid_from_occ(occ, 0.1, "room")
    return types.SimpleNamespace(grid=grid, d_so_m=static_distance_m(grid))


def rect_points(rect: np.ndarray, n: int = 12) -> np.ndarray:
    """Points on the outline of a person rectangle (x, y, yaw, length, width): its scan returns."""
    x, y, yaw, length, width = rect
    u = np.linspace(-0.5, 0.5, n)
    local = np.concatenate([
        np.stack([u * length, np.full(n, width / 2)], 1), np.stack([u * length, np.full(n, -width / 2)], 1),
        np.stack([np.full(n, length / 2), u * width], 1), np.stack([np.full(n, -length / 2), u * width], 1),
    ])
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * local[:, 0] - s * local[:, 1], y + s * local[:, 0] + c * local[:, 1]], 1)


def run_encounter(plan, robot_pose: Pose2D, person_xy, person_v_xy, *, seconds: float = 15.0,
                  layer: bool = True):
    """A stopped robot (its follower commands 0) and a person walking a straight line at constant
    velocity through it. Perfect tracking. Returns (min gap robot-person, min wall gap, robot poses)."""
    safety = SafetyLayer(plan.grid, plan.d_so_m, ROBOT)
    field = BlockedField.from_grid(plan.grid)
    x, y, yaw = robot_pose.x_m, robot_pose.y_m, robot_pose.yaw_rad
    v = w = 0.0
    p = np.array(person_xy, dtype=float)
    pv = np.array(person_v_xy, dtype=float)
    p_yaw = math.atan2(pv[1], pv[0])
    gaps, walls, poses = [], [], []
    for _ in range(round(seconds / DT)):
        rect = np.array([p[0], p[1], p_yaw, *PERSON])
        cmd = (0.0, 0.0)
        if layer:
            people = TrackedPeople(p[None], pv[None], np.array([0.3]))
            cmd = safety.filter(pose=Pose2D(x, y, yaw), velocity=(v, w), command=cmd, people=people,
                                obstacle_points_xy=rect_points(rect), dt_s=DT)
        v, w = limit_command(cmd[0], cmd[1], v_now_mps=v, w_now_rps=w, robot=ROBOT, dt_s=DT)
        x, y, yaw = (float(a) for a in integrate_arc(x, y, yaw, v, w, DT))
        p = p + pv * DT
        rect = np.array([p[0], p[1], p_yaw, *PERSON])
        gaps.append(float(disc_rect_clearance_m(np.array([x, y]), ROBOT.radius_m, rect[None])[0]))
        walls.append(bool(discs_hit_blocked(field, np.array([[x, y]]), ROBOT.radius_m)[0]))
        poses.append((x, y, yaw))
    return min(gaps), any(walls), np.array(poses)


def test_prediction_is_constant_velocity():
    out = predict_people(np.array([[1.0, 2.0], [0.0, 0.0]]), np.array([[0.5, 0.0], [0.0, -1.0]]),
                         np.array([0.0, 1.0, 2.5]))
    assert out.shape == (3, 2, 2)
    np.testing.assert_allclose(out[:, 0], [[1.0, 2.0], [1.5, 2.0], [2.25, 2.0]])
    np.testing.assert_allclose(out[:, 1], [[0.0, 0.0], [0.0, -1.0], [0.0, -2.5]])


@pytest.mark.parametrize("field,value", [("horizon_s", 0.0), ("n_v", 1), ("margin_m", -0.1),
                                         ("step_s", 9.0), ("clearance_cap_m", 0.0)])
def test_config_validation(field, value):
    with pytest.raises(ConfigError):
        SafetyLayerConfig(**{field: value})


def test_no_threat_leaves_the_command_alone():
    plan = room()
    layer = SafetyLayer(plan.grid, plan.d_so_m, ROBOT)
    far = TrackedPeople(np.array([[10.0, 5.0]]), np.array([[0.0, 0.2]]), np.array([0.3]))
    cmd = layer.filter(pose=Pose2D(2.0, 2.0, 0.0), velocity=(0.3, 0.1), command=(0.35, 0.05), people=far,
                       obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
    assert cmd == (0.35, 0.05) and not layer.last_evading
    # a person walking away from the robot is no threat either, however close
    away = TrackedPeople(np.array([[2.9, 2.0]]), np.array([[0.3, 0.0]]), np.array([0.3]))
    assert layer.filter(pose=Pose2D(2.0, 2.0, 0.0), velocity=(0.0, 0.0), command=(0.0, 0.0), people=away,
                        obstacle_points_xy=np.zeros((0, 2)), dt_s=DT) == (0.0, 0.0)


@pytest.mark.parametrize("speed_mps", [ROBOT.v_max_mps / 3.0, ROBOT.v_max_mps])  # slow and fast people
def test_person_walking_at_a_stopped_robot_on_an_open_floor_is_evaded(speed_mps):
    plan = room()
    start = Pose2D(6.0, 3.0, 0.0)
    seconds = 5.0 / speed_mps  # the person walks 5 m, through the robot's place
    gap_off, _, _ = run_encounter(plan, start, (9.0, 3.0), (-speed_mps, 0.0), seconds=seconds, layer=False)
    assert gap_off <= 0.0  # without the layer the person walks into the robot
    gap, hit_wall, poses = run_encounter(plan, start, (9.0, 3.0), (-speed_mps, 0.0), seconds=seconds)
    assert gap > 0.0 and not hit_wall
    assert np.hypot(poses[-1, 0] - 6.0, poses[-1, 1] - 3.0) > 0.3  # it moved out of the way


@pytest.mark.parametrize("person,velocity", [
    ((9.0, 0.75), (-1 / 6, 0.0)),  # along the wall, straight at the robot
    ((6.0, 3.5), (0.0, -1 / 6)),  # from the open side, pressing it towards the wall
])
def test_beside_a_wall_it_evades_without_entering_the_wall(person, velocity):
    plan = room(wall_row=2)  # the wall's edge at y = 0.3 m: the robot at y = 0.75 has 0.25 m to it
    gap_off, _, _ = run_encounter(plan, Pose2D(6.0, 0.75, 0.0), person, velocity, seconds=25.0, layer=False)
    assert gap_off <= 0.0
    gap, hit_wall, _ = run_encounter(plan, Pose2D(6.0, 0.75, 0.0), person, velocity, seconds=25.0)
    assert not hit_wall
    assert gap > 0.0


@settings(max_examples=25, deadline=None)
@given(x=st.floats(1.0, 11.0), y=st.floats(1.0, 5.0), yaw=st.floats(-math.pi, math.pi),
       v=st.floats(0.0, 0.5), w=st.floats(-1.5, 1.5), px=st.floats(0.5, 11.5), py=st.floats(0.5, 5.5),
       pvx=st.floats(-0.5, 0.5), pvy=st.floats(-0.5, 0.5))
def test_commands_stay_within_the_limits(x, y, yaw, v, w, px, py, pvx, pvy):
    plan = room()
    layer = SafetyLayer(plan.grid, plan.d_so_m, ROBOT)
    people = TrackedPeople(np.array([[px, py]]), np.array([[pvx, pvy]]), np.array([0.3]))
    cv, cw = layer.filter(pose=Pose2D(x, y, yaw), velocity=(v, w), command=(v, w), people=people,
                          obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
    assert 0.0 <= cv <= ROBOT.v_max_mps and abs(cw) <= ROBOT.w_max_rps
    assert v - ROBOT.brake_mps2 * DT - 1e-9 <= cv <= v + ROBOT.accel_mps2 * DT + 1e-9
    assert abs(cw - w) <= ROBOT.alpha_rps2 * DT + 1e-9


@pytest.mark.parametrize("follower", ["paper", "dwa"])
def test_the_stage_puts_the_layer_after_either_follower(follower):
    """FollowerStage with the layer: a robot standing at its path's end (the follower brakes) and a
    person walking at it from 0.8 m: the command moves it; without the layer (or without the
    tracks) it stays."""
    from common import messages as m
    from common.mission.follower_stage import FollowerStage

    plan = room()
    plan.cspace_free = plan.d_so_m >= ROBOT.radius_m
    pose = m.Pose(stamp_s=0.0, step=0, x_m=6.0, y_m=3.0, yaw_rad=0.0, v_mps=0.0, w_rps=0.0)
    path = m.Path(stamp_s=0.0, step=0, points_xy=np.array([[6.0, 3.0]]), replanned=True, planning_ms=0.0)
    rect = np.array([6.8, 3.0, math.pi, *PERSON])
    points = m.ObstaclePoints(stamp_s=0.0, step=0, points_xy=rect_points(rect))
    people = m.Obstacles(stamp_s=0.0, step=0, track_ids=np.array([0]), positions_xy=np.array([[6.8, 3.0]]),
                         velocities_xy=np.array([[-0.3, 0.0]]), radii_m=np.array([0.25]),
                         visible=np.array([True]), alive=np.array([True]), points_xy=points.points_xy)
    moved = []
    for layer, tracks in ((False, people), (True, None), (True, people)):
        stage = FollowerStage(plan, robot=ROBOT, follower=follower, dt_s=DT, safety_layer=layer)
        cmd = stage.update(pose, path, points, tracks)
        moved.append(cmd.v_mps != 0.0 or cmd.w_rps != 0.0)
    assert moved == [False, False, True]


def test_with_a_person_near_the_followers_own_command_into_a_wall_is_replaced():
    # an evasion can leave the robot off its path beside a wall; the follower then heads for its path
    # across the wall's corner. With a person near, the layer vets the follower's command too.
    plan = room(wall_row=2)  # the wall's edge at y = 0.3 m
    layer = SafetyLayer(plan.grid, plan.d_so_m, ROBOT)
    pose = Pose2D(6.0, 0.56, -math.pi / 2)  # 0.06 m of clearance, facing the wall
    person = TrackedPeople(np.array([[7.2, 1.2]]), np.array([[-0.3, 0.0]]), np.array([0.3]))
    into_wall = (0.5, 0.0)
    cmd = layer.filter(pose=pose, velocity=(0.3, 0.0), command=into_wall, people=person,
                       obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
    assert cmd != into_wall and layer.last_evading
    # driven for 2 s, the layer's commands never touch the wall
    field = BlockedField.from_grid(plan.grid)
    x, y, yaw, v, w = pose.x_m, pose.y_m, pose.yaw_rad, 0.3, 0.0
    p = np.array([7.2, 1.2])
    for _ in range(20):
        people = TrackedPeople(p[None], np.array([[-0.3, 0.0]]), np.array([0.3]))
        c = layer.filter(pose=Pose2D(x, y, yaw), velocity=(v, w), command=into_wall, people=people,
                         obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
        v, w = limit_command(c[0], c[1], v_now_mps=v, w_now_rps=w, robot=ROBOT, dt_s=DT)
        x, y, yaw = (float(a) for a in integrate_arc(x, y, yaw, v, w, DT))
        p = p + np.array([-0.3, 0.0]) * DT
        assert not discs_hit_blocked(field, np.array([[x, y]]), ROBOT.radius_m)[0]


def test_with_no_person_in_sight_a_command_into_a_wall_is_replaced_too():
    # the follower tracks a path that passes 2 cm from a wall's corner and cuts it (small, 25 slow
    # people, seed 0, 282 s, with the cosine follower): no person near, so before the layer let it
    # through. Now it vets any command that moves, against walls and scan returns.
    plan = room(wall_row=2)  # the wall's edge at y = 0.3 m
    layer = SafetyLayer(plan.grid, plan.d_so_m, ROBOT)
    pose = Pose2D(6.0, 0.56, -math.pi / 2)  # 0.06 m of clearance, facing the wall
    none = TrackedPeople.empty()
    into_wall = (0.5, 0.0)
    cmd = layer.filter(pose=pose, velocity=(0.3, 0.0), command=into_wall, people=none,
                       obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
    assert cmd != into_wall and cmd[0] < 0.3  # it brakes (and may turn) instead
    field = BlockedField.from_grid(plan.grid)
    x, y, yaw, v, w = pose.x_m, pose.y_m, pose.yaw_rad, 0.3, 0.0
    for _ in range(20):  # driven for 2 s with the follower insisting: never in the wall
        c = layer.filter(pose=Pose2D(x, y, yaw), velocity=(v, w), command=into_wall, people=none,
                         obstacle_points_xy=np.zeros((0, 2)), dt_s=DT)
        v, w = limit_command(c[0], c[1], v_now_mps=v, w_now_rps=w, robot=ROBOT, dt_s=DT)
        x, y, yaw = (float(a) for a in integrate_arc(x, y, yaw, v, w, DT))
        assert not discs_hit_blocked(field, np.array([[x, y]]), ROBOT.radius_m)[0]
    # in the open (no wall or return within a second's reach) the command is passed as it is
    assert layer.filter(pose=Pose2D(6.0, 3.0, 0.0), velocity=(0.5, 0.0), command=(0.5, 0.1), people=none,
                        obstacle_points_xy=np.zeros((0, 2)), dt_s=DT) == (0.5, 0.1)
