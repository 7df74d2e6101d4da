"""The Simulator as a whole: determinism, clock and stamps, validation, independence from the planner."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import box

from common.errors import ConfigError, ScenarioError, UserInputError
from common.geometry import Pose2D
from common.grid import GridMap
from common.robot import RobotConfig
from common.sim import SimConfig, Simulator

RES = 0.1


def hall() -> GridMap:
    occ = np.zeros((80, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 50] = True
    occ[35:45, 50] = False
    for r, c in [(20, 20), (60, 30), (20, 75), (55, 80)]:
        occ[r : r + 4, c : c + 4] = True
    return GridMap("hall", ~occ, occ, RES)


REGIONS = (box(1.0, 1.0, 4.5, 7.0), box(5.5, 1.0, 9.0, 7.0))


def run(seed: int, steps: int = 150, prepare=lambda i: False):
    sim = Simulator(hall(), robot=RobotConfig(), start=Pose2D(2.5, 4.0, 0.0), people_regions=REGIONS,
                    n_people=12, speed="fast", seed=seed)
    people, scans, poses = [], [], []
    for i in range(steps):
        if prepare(i):
            before = sim.people()
            sim.prepare_step()
            sim.prepare_step()  # a second call changes nothing
            assert sim.people().tobytes() == before.tobytes()  # queries still see this step
        sim.step(0.4, 0.6 * math.sin(0.05 * i))
        people.append(sim.people())
        poses.append((sim.robot_pose.x_m, sim.robot_pose.y_m, sim.robot_pose.yaw_rad))
        if i % 10 == 0:
            scans.append(sim.scan().ranges_m)
    return np.array(people), np.array(scans), np.array(poses)


def test_same_seed_same_run_bit_for_bit():
    a, b = run(11), run(11)
    for x, y in zip(a, b, strict=True):
        assert x.tobytes() == y.tobytes()


def test_drawing_the_people_ahead_changes_nothing():
    # the simulator service draws the crowd's next step while the planners compute the command
    plain = run(11)
    for prepare in (lambda i: True, lambda i: i % 3 == 1):
        for x, y in zip(plain, run(11, prepare=prepare), strict=True):
            assert x.tobytes() == y.tobytes()


@pytest.mark.parametrize("crowd", ["paper", "reactive"])
def test_a_snapshot_taken_after_drawing_ahead_resumes_identically(crowd):
    from common import state_codec as sc

    def build(seed):
        return Simulator(hall(), robot=RobotConfig(), start=Pose2D(2.5, 4.0, 0.0), people_regions=REGIONS,
                         n_people=12, speed="fast", seed=seed, crowd=crowd)

    sim = build(5)
    for _ in range(20):
        sim.step(0.3, 0.1)
    sim.prepare_step()
    state = sim.state()
    assert state["crowd_next"] is not None  # the people's next step, drawn ahead, is part of the state
    twin = build(99)  # another seed: everything that moves comes from the state
    twin.restore(sc.unpack(sc.pack(state)))
    for _ in range(20):
        sim.step(0.3, -0.1)
        twin.step(0.3, -0.1)
        assert sim.people().tobytes() == twin.people().tobytes()
        assert sim.scan().ranges_m.tobytes() == twin.scan().ranges_m.tobytes()


def test_different_seed_different_run():
    a, b = run(11, steps=30), run(12, steps=30)
    assert not np.array_equal(a[0], b[0])
    assert np.array_equal(a[2], b[2])  # the robot does not depend on the seed


def test_clock_and_scan_stamps():
    sim = Simulator(hall(), robot=RobotConfig(), start=Pose2D(2.5, 4.0, 0.0), seed=0,
                    cfg=SimConfig(dt_s=0.05))
    assert sim.time_s == 0.0 and sim.step_index == 0
    assert sim.scan().stamp_s == 0.0
    for _ in range(37):
        sim.step(0.1, 0.0)
    assert sim.step_index == 37
    assert math.isclose(sim.time_s, 37 * 0.05)
    assert sim.scan().stamp_s == sim.time_s
    assert sim.people().shape == (0, 5)


def test_people_rows_and_start_distance():
    sim = Simulator(hall(), robot=RobotConfig(), start=Pose2D(2.5, 4.0, 0.0), people_regions=REGIONS,
                    n_people=10, speed="slow", seed=1)
    p = sim.people()
    assert p.shape == (10, 5) and p.dtype == np.float64
    assert np.all(p[:, 3] == 0.5) and np.all(p[:, 4] == 0.35)
    assert np.all(np.hypot(p[:, 0] - 2.5, p[:, 1] - 4.0) >= 1.5)
    p[:, 0] = 0.0  # a copy: the simulator is unaffected
    assert np.all(sim.people()[:, 0] > 0.0)


def test_validation_errors_are_user_errors():
    grid = hall()
    with pytest.raises(ScenarioError):
        Simulator(grid, robot=RobotConfig(), start=Pose2D(5.05, 2.0, 0.0), seed=0)  # on the wall
    with pytest.raises(ScenarioError):
        Simulator(grid, robot=RobotConfig(), start=Pose2D(-3.0, 2.0, 0.0), seed=0)  # off the map
    with pytest.raises(ConfigError):
        Simulator(grid, robot=RobotConfig(), start=Pose2D(2.5, 4.0, 0.0), speed="brisk", seed=0)
    with pytest.raises(ConfigError):
        Simulator(grid, robot=RobotConfig(), start=Pose2D(2.5, 4.0, 0.0), n_people=-1, seed=0)
    assert issubclass(ConfigError, UserInputError) and issubclass(ScenarioError, UserInputError)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"dt_s": 0.0},
        {"laser_beams": 0},
        {"laser_beams": 7.5},
        {"laser_range_max_m": 0.01},
        {"laser_fov_rad": 7.0},
        {"person_width_m": -1.0},
        {"still_s": (3.0, 1.0)},
        {"turn_left_s": (0.0, 1.0)},
        {"region_escape_prob": 1.5},
        {"max_redraws": -1},
        {"min_start_distance_m": float("nan")},
        {"person_margin_m": -0.1},
    ],
)
def test_sim_config_rejects_bad_values(kwargs):
    with pytest.raises(ConfigError):
        SimConfig(**kwargs)


def test_sim_config_accepts_toml_arrays():
    cfg = SimConfig(still_s=[2.0, 4.0])
    assert cfg.still_s == (2.0, 4.0)
    assert math.isclose(SimConfig().laser_increment_rad, 2 * math.pi / 720)


def test_simulator_does_not_import_the_planner():
    root = Path(__file__).resolve().parents[1]
    code = (
        "import sys, common.sim; "
        "bad = [m for m in sys.modules if m.startswith(('common.planning', 'common.perception', "
        "'common.follower', 'common.offline', 'zenoh', 'rerun'))]; print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
