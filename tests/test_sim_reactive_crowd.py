"""The reactive crowd (common/sim/social_force.py, reactive_crowd.py): known answers and invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_offline_support import grid_from_occ

from common.errors import ConfigError
from common.geometry import Pose2D
from common.raycast import BlockedField
from common.robot import RobotConfig
from common.sim.collision import discs_hit_blocked
from common.sim.config import SimConfig
from common.sim.people import person_clear_radius_m
from common.sim.social_force import SocialForceConfig, repulsion, sees_point
from common.sim.world import Simulator

ROBOT = RobotConfig()


def room_grid(*, pillar: bool = True):
    """A 10 m x 6 m room (0.1 m cells), walls on the border and a pillar in the middle."""
    occ = np.zeros((60, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    if pillar:
        occ[25:35, 45:55] = True
    return grid_from_occ(occ, 0.1, "room")


GRID = room_grid()


def simulate(seed: int, *, attentiveness: float = 1.0, robot_path=None, steps: int = 150, n: int = 8,
             speed: str = "slow"):
    """People poses [steps, N, 3] with the robot following ``robot_path(k) -> (v, w)`` (default still)."""
    sim = Simulator(GRID, robot=ROBOT, start=Pose2D(2.0, 3.0, 0.0), n_people=n, speed=speed, seed=seed,
                    crowd="reactive", attentiveness=attentiveness)
    out = []
    for k in range(steps):
        v, w = robot_path(k) if robot_path is not None else (0.0, 0.0)
        sim.step(v, w)
        out.append(sim.crowd.pose.copy())
    return np.array(out), sim


def test_repulsion_known_answer():
    # two bodies 1 m apart on the x axis, r_sum 0.6, A = 2, B = 0.3: |f| = 2 exp(-0.4 / 0.3)
    f = repulsion(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([[1.0, 0.0]]), r_sum_m=0.6,
                  a_mps2=2.0, b_m=0.3, anisotropy=1.0, max_mps2=10.0)
    np.testing.assert_allclose(f[0, 0], [-2.0 * math.exp(-0.4 / 0.3), 0.0])
    # what is behind counts with the weight lambda
    g = repulsion(np.array([[0.0, 0.0]]), np.array([[-1.0, 0.0]]), np.array([[1.0, 0.0]]), r_sum_m=0.6,
                  a_mps2=2.0, b_m=0.3, anisotropy=0.25, max_mps2=10.0)
    np.testing.assert_allclose(g[0, 0], 0.25 * f[0, 0])


def test_line_of_sight_range_and_field_of_view():
    field = BlockedField.from_grid(GRID)
    pos = np.array([[3.0, 3.0], [3.0, 3.0], [3.0, 1.0], [3.0, 3.0]])
    heading = np.array([0.0, math.pi, 0.0, 0.0])
    # robot at (7, 3): behind the pillar for the first (blocked), behind the second's back (fov),
    # in plain view of the third; the fourth looks at a point 20 m away (range)
    seen = sees_point(field, pos[:3], heading[:3], np.array([7.0, 3.0]), range_m=8.0,
                      fov_rad=math.radians(200))
    assert seen.tolist() == [False, False, True]
    assert not sees_point(field, pos[3:], heading[3:], np.array([7.0, 1.0]), range_m=2.0, fov_rad=6.0)[0]


def test_config_validation():
    with pytest.raises(ConfigError):
        SocialForceConfig(tau_s=0.0)
    with pytest.raises(ConfigError):
        SocialForceConfig(anisotropy=1.5)


def test_a_person_in_the_robots_way_steps_aside_when_attentive():
    # one person standing still in front of a robot driving at it: attentive, they move away
    def drive(k):
        return (0.3, 0.0)

    gaps = {}
    for share in (0.0, 1.0):
        sim = Simulator(room_grid(pillar=False), robot=ROBOT, start=Pose2D(2.0, 3.0, 0.0), n_people=1,
                        seed=3, crowd="reactive", attentiveness=share)
        crowd = sim.crowd
        crowd.pose[0] = (4.0, 3.0, math.pi)  # facing the robot
        crowd.kind[0] = 0
        crowd.remaining_s[0] = 100.0  # standing still the whole time
        closest = math.inf
        for _ in range(80):  # 2.4 m: through the person's place
            sim.step(*drive(0))
            closest = min(closest, float(np.hypot(*(crowd.pose[0, :2] - np.array(sim.robot_pose.xy)))))
        gaps[share] = closest
    assert gaps[0.0] < 0.05  # inattentive: it stays, the robot drives into it
    assert gaps[1.0] > gaps[0.0] + 0.2


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), speed=st.sampled_from(["slow", "fast"]))
def test_invariants(seed, speed):
    def circle(k):
        return (0.4, 0.5)

    poses, sim = simulate(seed, robot_path=circle, speed=speed)
    again, _ = simulate(seed, robot_path=circle, speed=speed)
    np.testing.assert_array_equal(poses, again)  # one seed, one crowd
    field = BlockedField.from_grid(GRID)
    radius = person_clear_radius_m(SimConfig())
    for frame in poses:  # never inside a wall
        assert not discs_hit_blocked(field, frame[:, :2], radius).any()
    step = np.hypot(*np.diff(poses[:, :, :2], axis=0).transpose(2, 0, 1))  # [T-1, N]
    assert step.max() <= sim.crowd.speed_cap_mps * SimConfig().dt_s + 1e-9  # speeds bounded


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_attentiveness_zero_ignores_the_robot(seed):
    still, _ = simulate(seed, attentiveness=0.0, steps=100)
    moving, _ = simulate(seed, attentiveness=0.0, steps=100, robot_path=lambda k: (0.5, 0.3))
    np.testing.assert_array_equal(still, moving)
    # with everyone attentive the robot's motion changes the crowd (somebody sees it)
    a, _ = simulate(seed, attentiveness=1.0, steps=100)
    b, _ = simulate(seed, attentiveness=1.0, steps=100, robot_path=lambda k: (0.5, 0.3))
    assert not np.array_equal(a, b)


def test_paper_crowd_unchanged_by_the_option():
    a = Simulator(GRID, robot=ROBOT, start=Pose2D(2.0, 3.0, 0.0), n_people=6, seed=5)
    b = Simulator(GRID, robot=ROBOT, start=Pose2D(2.0, 3.0, 0.0), n_people=6, seed=5, crowd="paper",
                  attentiveness=0.0)
    for _ in range(50):
        a.step(0.5, 0.2)
        b.step(0.0, 0.0)  # the paper's people ignore the robot
    np.testing.assert_array_equal(a.people(), b.people())
