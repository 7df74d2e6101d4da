"""Follower protocol and registry (paper Sec. 7.2.3: the follower can be replaced)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from common.errors import ConfigError
from common.follower import FOLLOWERS, Follower, make_follower, register_follower
from common.follower.paper import PaperFollower, PaperFollowerConfig
from common.geometry import Pose2D
from common.grid import GridMap
from common.robot import RobotConfig


def tiny_plan():
    free = np.ones((10, 10), dtype=bool)
    return types.SimpleNamespace(grid=GridMap("t", free, ~free, 0.1), d_so_m=np.full((10, 10), 0.3),
                                 cspace_free=free)


def test_paper_follower_is_registered_and_built():
    f = make_follower("paper", plan=tiny_plan(), robot=RobotConfig())
    assert isinstance(f, PaperFollower) and isinstance(f, Follower)
    cfg = PaperFollowerConfig(min_lookahead_m=0.5)
    assert make_follower("paper", plan=tiny_plan(), robot=RobotConfig(), cfg=cfg)._cfg is cfg
    v, w = f.command(pose=Pose2D(0.2, 0.2, 0.0), velocity=(0.0, 0.0),
                     path_xy=np.array([[0.2, 0.2], [0.8, 0.2]]), obstacle_points_xy=np.zeros((0, 2)),
                     dt_s=0.1)
    assert v > 0 and abs(w) < 1e-9


def test_unknown_follower_is_a_config_error():
    with pytest.raises(ConfigError, match="paper"):
        make_follower("nope", plan=tiny_plan(), robot=RobotConfig())


def test_register_a_follower():
    class Stop:
        def __init__(self, plan, robot, cfg):
            self.cfg = cfg

        def command(self, *, pose, velocity, path_xy, obstacle_points_xy, dt_s):
            return 0.0, 0.0

        def reset(self):
            pass

        def state(self):  # a follower's snapshot is its own plain data (FollowerStage)
            return {}

        def restore(self, state):
            pass

    register_follower("stop_test", Stop)
    try:
        f = make_follower("stop_test", plan=tiny_plan(), robot=RobotConfig(), cfg=3)
        assert isinstance(f, Stop) and f.cfg == 3 and isinstance(f, Follower)
    finally:
        FOLLOWERS.unregister("stop_test")
    with pytest.raises(ConfigError):
        register_follower("", Stop)


def test_a_follower_name_registered_twice_is_refused():
    """`register_follower` used to overwrite silently: a second "paper" would have replaced Alg. 4-5."""
    before = FOLLOWERS["paper"]
    with pytest.raises(ConfigError, match="registered twice"):
        register_follower("paper", lambda plan, robot, cfg: None)
    assert FOLLOWERS["paper"] is before
    assert set(FOLLOWERS) == {"paper", "dwa"}  # importing `common.follower` registered both


def test_a_follower_stage_snapshot_is_a_versioned_dict_of_plain_data():
    """FollowerStage.state is `{"v": 2, ...}` with the follower's `state()`, not its private attributes,
    and a stage restored from it (through msgpack) gives the same commands."""
    from common import messages as m
    from common import state_codec as sc
    from common.mission.follower_stage import FollowerStage

    plan = tiny_plan()
    stage = FollowerStage(plan, robot=RobotConfig(), follower="paper", dt_s=0.1)
    path = m.Path(stamp_s=0.0, step=0, points_xy=np.array([[0.2, 0.2], [0.5, 0.2], [0.8, 0.5]]),
                  replanned=True, planning_ms=0.0)
    pose = m.Pose(stamp_s=0.0, step=0, x_m=0.2, y_m=0.2, yaw_rad=0.0, v_mps=0.0, w_rps=0.0)
    points = m.ObstaclePoints(stamp_s=0.0, step=0, points_xy=np.zeros((0, 2)))
    stage.update(pose, path, points)
    state = stage.state()
    assert state["v"] == 2 and state["follower"] == "paper"
    assert set(state["follower_state"]) >= {"idx", "path"}
    copy = FollowerStage(plan, robot=RobotConfig(), follower="paper", dt_s=0.1)
    copy.restore(sc.unpack(sc.pack(state)))
    pose1 = m.Pose(stamp_s=0.1, step=1, x_m=0.25, y_m=0.21, yaw_rad=0.1, v_mps=0.2, w_rps=0.0)
    assert copy.update(pose1, path, points) == stage.update(pose1, path, points)
    with pytest.raises(sc.StateError, match="version"):
        copy.restore({**state, "v": 1})
