"""Robot kinematics of the simulator: limits (property) and exact arc integration (known answers)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.geometry import Pose2D
from common.grid import GridMap
from common.robot import RobotConfig
from common.sim import Simulator
from common.sim.kinematics import integrate_arc, limit_command

ROBOT = RobotConfig()
DT = 0.1
EPS = 1e-12

commands = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(
    v_cmd=commands,
    w_cmd=commands,
    v_now=st.floats(0.0, ROBOT.v_max_mps),
    w_now=st.floats(-ROBOT.w_max_rps, ROBOT.w_max_rps),
)
def test_limits_hold_for_any_command(v_cmd, w_cmd, v_now, w_now):
    v, w = limit_command(v_cmd, w_cmd, v_now_mps=v_now, w_now_rps=w_now, robot=ROBOT, dt_s=DT)
    assert 0.0 <= v <= ROBOT.v_max_mps
    assert -ROBOT.w_max_rps <= w <= ROBOT.w_max_rps
    assert v - v_now <= ROBOT.accel_mps2 * DT + EPS
    assert v_now - v <= ROBOT.brake_mps2 * DT + EPS
    assert abs(w - w_now) <= ROBOT.alpha_rps2 * DT + EPS


def test_limits_known_values():
    # from rest, full command: accel 1.0 m/s^2 * 0.1 s, alpha 3 rad/s^2 * 0.1 s
    assert limit_command(5.0, 5.0, v_now_mps=0.0, w_now_rps=0.0, robot=ROBOT, dt_s=DT) == (
        0.1,
        0.30000000000000004,
    )
    # braking from 0.5 to 0: brake 2.0 m/s^2 * 0.1 s; reverse is not allowed
    v, _ = limit_command(-1.0, 0.0, v_now_mps=0.5, w_now_rps=0.0, robot=ROBOT, dt_s=DT)
    assert math.isclose(v, 0.3)
    v, w = limit_command(float("nan"), float("nan"), v_now_mps=0.05, w_now_rps=0.1, robot=ROBOT, dt_s=DT)
    assert (v, w) == (0.0, 0.0)


def test_quarter_circle_arc_is_exact():
    # v = 1, w = pi/2 for 1 s: quarter circle of radius 2/pi turning left
    x, y, yaw = integrate_arc(0.0, 0.0, 0.0, 1.0, math.pi / 2, 1.0)
    r = 2.0 / math.pi
    assert math.isclose(float(x), r, abs_tol=1e-12)
    assert math.isclose(float(y), r, abs_tol=1e-12)
    assert math.isclose(float(yaw), math.pi / 2, abs_tol=1e-12)


def test_straight_line_and_split_steps_agree():
    x, y, yaw = integrate_arc(1.0, 2.0, 0.5, 0.4, 0.0, 2.0)
    assert np.allclose([x, y, yaw], [1.0 + 0.8 * math.cos(0.5), 2.0 + 0.8 * math.sin(0.5), 0.5])
    # constant (v, w): ten steps of dt/10 land exactly where one step of dt does
    p = (0.3, -0.2, 2.9)
    one = integrate_arc(*p, 0.45, -1.3, 1.0)
    q = p
    for _ in range(10):
        q = integrate_arc(*q, 0.45, -1.3, 0.1)
    assert np.allclose(one, q, atol=1e-12)


def test_integrate_arc_is_vectorised():
    x, y, yaw = integrate_arc(np.zeros(3), np.zeros(3), np.zeros(3), np.array([0.0, 1.0, 1.0]),
                              np.array([1.0, 0.0, -math.pi / 2]), 1.0)
    assert x.shape == (3,)
    assert np.allclose(x, [0.0, 1.0, 2.0 / math.pi])
    assert np.allclose(y, [0.0, 0.0, -2.0 / math.pi])
    assert np.allclose(yaw, [1.0, 0.0, -math.pi / 2])


def _open_grid() -> GridMap:
    free = np.ones((200, 200), dtype=bool)
    return GridMap("open", free, ~free, 0.1)


def test_simulator_robot_ramps_to_the_limits_and_turns_in_place():
    sim = Simulator(_open_grid(), robot=ROBOT, start=Pose2D(10.0, 10.0, 0.0), seed=0)
    speeds = []
    for _ in range(10):
        sim.step(2.0, 0.0)
        speeds.append(sim.robot_velocity[0])
    assert np.allclose(speeds[:5], [0.1, 0.2, 0.3, 0.4, 0.5])
    assert speeds[-1] == ROBOT.v_max_mps
    # distance = 0.1 s * (0.1 + 0.2 + 0.3 + 0.4 + 0.5) + 5 steps at 0.5 m/s * 0.1 s
    assert math.isclose(sim.robot_pose.x_m - 10.0, 0.15 + 0.25, abs_tol=1e-9)
    assert sim.robot_pose.y_m == 10.0
    sim2 = Simulator(_open_grid(), robot=ROBOT, start=Pose2D(10.0, 10.0, 0.0), seed=0)
    for _ in range(20):
        sim2.step(0.0, 9.0)
    assert sim2.robot_velocity == (0.0, ROBOT.w_max_rps)
    assert (sim2.robot_pose.x_m, sim2.robot_pose.y_m) == (10.0, 10.0)
