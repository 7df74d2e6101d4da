"""Previews of a lockstep step: computed ahead, adopted only when exact, identical either way.

The simulator previews step k+1 for the follower's preview of the command; the follower previews
its command before the path of the step arrives (docs/architecture.md, "Lockstep")."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common import messages as m
from common.mission.config import MissionConfig
from common.mission.follower_stage import FollowerStage
from common.mission.perception_stage import PerceptionStage
from common.mission.planner_stage import PlannerStage
from common.mission.setup import prepare_mission
from common.mission.sim_side import SimulationSide


@pytest.fixture(scope="module")
def setup():
    return prepare_mission(MissionConfig(map="small", obstacles=25, seed=0, max_time_s=60.0))


def running(k: int) -> m.MissionStatus:
    return m.MissionStatus(stamp_s=0.0, step=k, state="running", monitored_ratio=0.0, detail="")


def cmd(k: int, v: float, w: float) -> m.CmdVel:
    return m.CmdVel(stamp_s=0.1 * k, step=k, v_mps=v, w_rps=w)


COMMANDS = st.lists(
    st.tuples(st.floats(-0.5, 0.5), st.floats(-2.0, 2.0), st.sampled_from(["none", "right", "wrong"])),
    min_size=1,
    max_size=40,
)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(commands=COMMANDS)
def test_adopting_a_preview_is_stepping_bit_for_bit(setup, commands):
    plain, ahead = SimulationSide(setup), SimulationSide(setup)
    for v, w, kind in commands:
        a, b = plain.sense(), ahead.sense()
        assert a.pose == b.pose and a.clock == b.clock
        assert a.scan.ranges_m.tobytes() == b.scan.ranges_m.tobytes()
        k = a.pose.step
        c = cmd(k, v, w)
        preview = None
        if kind == "right":
            preview = ahead.preview(c)
        elif kind == "wrong":  # a preview for another command is ignored
            preview = ahead.preview(cmd(k, v + 0.01, w))
        plain.advance(c, running(k))
        ahead.advance(c, running(k), preview)
        assert plain.end_reason == ahead.end_reason
        if plain.end_reason is not None:
            break
    assert plain.trajectory_array().tobytes() == ahead.trajectory_array().tobytes()
    assert plain.metrics.clearances_m == ahead.metrics.clearances_m
    assert plain.metrics.path_length_m == ahead.metrics.path_length_m
    assert plain.sim.people().tobytes() == ahead.sim.people().tobytes()


def test_a_preview_changes_nothing_until_adopted(setup):
    side = SimulationSide(setup)
    before = side.sense()
    preview = side.preview(cmd(0, 0.3, 0.5))
    assert side.sim.step_index == 0 and preview.sensed.pose.step == 1
    again = side.sense()
    assert again.pose == before.pose and again.scan.ranges_m.tobytes() == before.scan.ranges_m.tobytes()
    assert preview.sensed.pose != before.pose  # it did move the robot, in the preview
    side.advance(cmd(0, 0.3, 0.5), running(0), preview)
    assert side.sense().pose == preview.sensed.pose


def test_a_preview_of_another_step_or_an_ended_mission_is_not_used(setup):
    side = SimulationSide(setup)
    side.sense()
    stale = side.preview(cmd(0, 0.2, 0.0))
    side.advance(cmd(0, 0.2, 0.0), running(0))  # stepped without it
    side.advance(cmd(1, 0.2, 0.0), running(1), stale)  # step 1 with step 0's preview: ignored
    assert side.sim.step_index == 2
    with pytest.raises(ValueError):
        side.sim.adopt(stale.world)  # not a preview of the current step
    side.sense()
    p = side.preview(cmd(2, 0.2, 0.0))
    stopped = m.MissionStatus(stamp_s=0.0, step=2, state="stuck", monitored_ratio=0.0, detail="")
    assert side.advance(cmd(2, 0.2, 0.0), stopped, p) == "stuck"
    assert side.sim.step_index == 2  # the world did not move


@pytest.mark.parametrize("follower", ["paper", "dwa"])
def test_follower_preview_stands_for_an_unchanged_path_and_undo_restores(setup, follower):
    cfg = setup.cfg
    side = SimulationSide(setup)
    per = PerceptionStage(setup.plan, setup.target, setup.perception_config())
    pl = PlannerStage(setup.plan, setup.target, cfg, visibility_range_m=setup.visibility_range_m)
    plain = FollowerStage(setup.plan, robot=cfg.robot, follower=follower, dt_s=cfg.dt_s)
    ahead = FollowerStage(setup.plan, robot=cfg.robot, follower=follower, dt_s=cfg.dt_s)
    kept = undone = 0
    for _ in range(120):
        s = side.sense()
        p = per.update(s.scan)
        q = pl.update(s.pose, p.obstacles, p.areas, p.observed)
        c_plain = plain.update(s.pose, q.path, p.points)
        preview, token = ahead.preview(s.pose, p.points)
        if ahead.path_changes(q.path):
            ahead.undo(token)
            c_ahead = ahead.update(s.pose, q.path, p.points)
            undone += 1
        else:
            assert preview == c_plain
            c_ahead = preview
            kept += 1
        assert c_ahead == c_plain
        side.advance(c_plain, q.status)
        if side.end_reason is not None:
            break
    assert kept > 20 and undone > 2  # both branches ran
    np.testing.assert_array_equal(plain._path_xy, ahead._path_xy)
