"""Each service alone, as a real process on loopback Zenoh, fed recorded inputs.

A harness node plays the rest of the stack: it answers the mission-config and map queries and
publishes the recorded inputs of each step; the service under test must answer every step
with exactly the messages the in-process stage produced for the same inputs. Waits are
conditions with deadlines (queue.wait_for), never sleeps.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from common import messages as m
from common.keys import Keys
from common.mission.config import MissionConfig
from common.mission.follower_stage import FollowerStage
from common.mission.perception_stage import PerceptionStage
from common.mission.planner_stage import PlannerStage
from common.mission.setup import resolve_config, setup_from_grid
from common.mission.sim_side import SimulationSide
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint
from services.runtime.service_base import map_msg

STEPS = 25
DEADLINE_S = 30.0


@dataclass
class Step:
    pose: m.Pose
    scan: m.Scan
    obstacles: m.Obstacles
    points: m.ObstaclePoints
    areas: m.DynamicAreas
    observed: m.ObservedDelta
    goal: m.Goal
    path: m.Path
    status: m.MissionStatus
    cmd: m.CmdVel


@dataclass
class Recording:
    cfg: MissionConfig
    map: m.MapMsg
    steps: list[Step]


@pytest.fixture(scope="module")
def recording() -> Recording:
    cfg, scenario = resolve_config(MissionConfig(map="small", seed=2, obstacles=10))
    setup = setup_from_grid(cfg, scenario.grid, scenario=scenario)
    side = SimulationSide(setup)
    per = PerceptionStage(setup.plan, setup.target, setup.perception_config())
    pl = PlannerStage(setup.plan, setup.target, cfg, visibility_range_m=setup.visibility_range_m)
    fo = FollowerStage(
        setup.plan, robot=cfg.robot, follower=cfg.follower, dt_s=cfg.dt_s, safety_layer=cfg.safety_layer
    )
    steps = []
    for _ in range(STEPS):
        s = side.sense()
        p = per.update(s.scan)
        q = pl.update(s.pose, p.obstacles, p.areas, p.observed)
        c = fo.update(s.pose, q.path, p.points, p.obstacles)
        steps.append(
            Step(s.pose, s.scan, p.obstacles, p.points, p.areas, p.observed, q.goal, q.path, q.status, c)
        )
        side.advance(c, q.status)
    assert any(len(st.path.points_xy) for st in steps), "the recording must contain a path"
    return Recording(cfg, map_msg(scenario.grid), steps)


class Harness:
    """The rest of the stack: a router node serving the set-up and publishing inputs."""

    def __init__(self, rec: Recording, robot: str) -> None:
        self.rec = rec
        self.keys = Keys(robot)
        self.endpoint = loopback_endpoint(free_tcp_port())
        self.node = Node("harness", self.keys, ZenohConfig(mode="router", listen=(self.endpoint,)))
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> Harness:
        self.node.open()
        cfg_msg = m.MissionConfigMsg(mission_id="test-mission", config_json=self.rec.cfg.to_json())
        self.node.queryable(self.keys.mission_config, lambda: cfg_msg)
        self.node.queryable(self.keys.map, lambda: self.rec.map)
        self.watch = self.node.watch_liveliness()
        return self

    def __exit__(self, *exc) -> None:
        for proc in self.procs:  # a test that failed midway leaves no service behind
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        self.node.close()

    def spawn(self, service: str) -> subprocess.Popen:
        argv = [
            sys.executable,
            "-m",
            f"services.{service}",
            "--robot",
            self.keys.robot,
            "--connect",
            self.endpoint,
            "--no-rrd",
            "--startup-timeout",
            str(DEADLINE_S),
        ]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.procs.append(proc)
        if not self.watch.wait_for(lambda alive: service in alive, timeout_s=DEADLINE_S):
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f"{service} did not become ready: {err}")
        return proc

    def finish(self, proc: subprocess.Popen) -> str:
        """End the mission (sim_status with history) and wait for the service to exit cleanly."""
        end = self.node.publisher(self.keys.sim_status, msg_type=m.MissionStatus, history=1)
        end.put(
            m.MissionStatus(stamp_s=0.0, step=0, state="stopped", monitored_ratio=0.0, detail="test over")
        )
        try:
            _, err = proc.communicate(timeout=DEADLINE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail("the service did not stop at the end of the mission")
        assert proc.returncode == 0, err
        return err


def _exchange(h: Harness, inputs: dict[str, type], outputs: dict[str, type], steps, *, garbage_on=None):
    """Publish each step's inputs and collect each step's outputs (resending once if late)."""
    pubs = {key: h.node.publisher(getattr(h.keys, key), msg_type=t) for key, t in inputs.items()}
    queues = {key: h.node.queue(getattr(h.keys, key), t, maxlen=512) for key, t in outputs.items()}
    got = []
    for i, st in enumerate(steps):
        if garbage_on is not None and i == 3:
            h.node.session.put(getattr(h.keys, garbage_on), b"\x93not a message")
        answers = {}
        for _attempt in range(3):
            for key, pub in pubs.items():
                pub.put(getattr(st, key))
            for key, q in queues.items():
                if key not in answers:
                    answers[key] = q.wait_for(
                        lambda msg, k=st.pose.step: msg.step == k, timeout_s=DEADLINE_S / 3
                    )
            if all(a is not None for a in answers.values()):
                break
            answers = {k: v for k, v in answers.items() if v is not None}
        assert all(answers.get(k) is not None for k in outputs), f"no answer for step {st.pose.step}"
        got.append(answers)
    return got


def test_perception_service_matches_the_stage(recording):
    with Harness(recording, "t-perception") as h:
        proc = h.spawn("perception")
        got = _exchange(
            h,
            {"scan": m.Scan, "pose": m.Pose},
            {"obstacle_points": m.ObstaclePoints, "obstacles": m.Obstacles, "dynamic_areas": m.DynamicAreas,
             "observed": m.ObservedDelta},
            _rename(recording.steps),
            garbage_on="scan",
        )
        err = h.finish(proc)
    for st, ans in zip(recording.steps, got, strict=True):
        assert ans["obstacle_points"] == st.points
        assert ans["obstacles"] == st.obstacles
        assert ans["dynamic_areas"] == st.areas
        assert ans["observed"] == st.observed
    assert sum(len(st.observed.cells_flat) for st in recording.steps) > 1000  # it really observed
    assert "rejected payload" in err  # the garbage was counted and logged, and the service carried on


def test_planner_service_matches_the_stage(recording):
    with Harness(recording, "t-planner") as h:
        proc = h.spawn("planner")
        got = _exchange(
            h,
            {
                "pose": m.Pose,
                "obstacles": m.Obstacles,
                "dynamic_areas": m.DynamicAreas,
                "observed": m.ObservedDelta,
            },
            {"goal": m.Goal, "path": m.Path, "mission_status": m.MissionStatus},
            _rename(recording.steps),
            garbage_on="pose",
        )
        h.finish(proc)
    for st, ans in zip(recording.steps, got, strict=True):
        assert ans["goal"] == st.goal
        # the planning time is a measurement; the rest of the status must agree
        assert dataclasses.replace(ans["mission_status"], planning_ms=0.0) == dataclasses.replace(
            st.status, planning_ms=0.0
        )
        path = ans["path"]
        assert path.replanned == st.path.replanned
        assert path.points_xy.tobytes() == st.path.points_xy.tobytes()


def test_follower_service_matches_the_stage(recording):
    with Harness(recording, "t-follower") as h:
        proc = h.spawn("follower")
        got = _exchange(
            h,
            {"pose": m.Pose, "path": m.Path, "obstacle_points": m.ObstaclePoints, "obstacles": m.Obstacles},
            {"cmd_vel": m.CmdVel},
            _rename(recording.steps),
        )
        h.finish(proc)
    for st, ans in zip(recording.steps, got, strict=True):
        assert ans["cmd_vel"] == st.cmd
    assert any(st.cmd.v_mps > 0 for st in recording.steps)


def test_follower_previews_the_command_before_the_path(recording):
    """Lockstep: pose and points first -> cmd_preview; then the path -> cmd_vel, the stage's command.

    The preview equals the command whenever the step's path leaves the follower's progress standing
    (not replanned, same points); on the other steps it is undone and the command is still exact."""
    steps = _rename(recording.steps)
    with Harness(recording, "t-follower-preview") as h:
        proc = h.spawn("follower")
        early = {key: h.node.publisher(getattr(h.keys, key), msg_type=t)
                 for key, t in (("pose", m.Pose), ("obstacle_points", m.ObstaclePoints),
                                ("obstacles", m.Obstacles))}
        pub_path = h.node.publisher(h.keys.path, msg_type=m.Path)
        previews = h.node.queue(h.keys.cmd_preview, m.CmdVel, maxlen=512)
        cmds = h.node.queue(h.keys.cmd_vel, m.CmdVel, maxlen=512)
        got = []
        for st in steps:
            k = st.pose.step
            for key, pub in early.items():
                pub.put(getattr(st, key))
            preview = previews.wait_for(lambda msg, k=k: msg.step == k, timeout_s=DEADLINE_S)
            assert preview is not None, f"no preview for step {k}"
            pub_path.put(st.path)
            cmd = cmds.wait_for(lambda msg, k=k: msg.step == k, timeout_s=DEADLINE_S)
            assert cmd is not None, f"no command for step {k}"
            got.append((st, preview, cmd))
        h.finish(proc)
    kept = 0
    for i, (st, preview, cmd) in enumerate(got):
        assert cmd == st.cmd
        prev_pts = got[i - 1][0].path.points_xy if i else None
        unchanged = i > 0 and not st.path.replanned and np.array_equal(st.path.points_xy, prev_pts)
        if unchanged:
            assert preview == cmd
            kept += 1
    assert kept >= 5  # the recording has steps that keep the path
    assert any(st.path.replanned for st, _, _ in got[1:])  # and steps where the preview is undone


def test_a_service_without_a_mission_exits_with_one_error_line():
    endpoint = loopback_endpoint(free_tcp_port())
    with Node("lonely-router", Keys("t-lonely"), ZenohConfig(mode="router", listen=(endpoint,))):
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "services.planner",
                "--robot",
                "t-lonely",
                "--connect",
                endpoint,
                "--no-rrd",
                "--startup-timeout",
                "1",
            ],
            capture_output=True,
            text=True,
            timeout=DEADLINE_S,
        )
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in proc.stderr


class _Renamed:
    """A recorded step seen under the key names (dynamic_areas, mission_status, cmd_vel, obstacle_points)."""

    def __init__(self, st: Step) -> None:
        self._st = st

    def __getattr__(self, name: str):
        alias = {"dynamic_areas": "areas", "mission_status": "status", "cmd_vel": "cmd",
                 "obstacle_points": "points"}
        return getattr(self._st, alias.get(name, name))


def _rename(steps: list[Step]) -> list[_Renamed]:
    return [_Renamed(st) for st in steps]


def test_a_late_planner_restores_the_cells_seen_so_far(recording):
    """Late joiner: the planner asks `observed_snapshot` and resumes from the mission state."""
    import numpy as np

    shape = tuple(recording.map.shape)
    seen = np.zeros(shape, dtype=bool)
    for st in recording.steps:
        seen.ravel()[st.observed.cells_flat] = True
    snap = m.ObservedSnapshot.from_masks(9.9, 99, seen, np.zeros(shape, dtype=bool))
    with Harness(recording, "t-late") as h:
        h.node.queryable(h.keys.observed_snapshot, lambda: snap)
        proc = h.spawn("planner")
        first = _rename(recording.steps[:1])
        got = _exchange(h, {"pose": m.Pose, "obstacles": m.Obstacles, "dynamic_areas": m.DynamicAreas,
                            "observed": m.ObservedDelta},
                        {"mission_status": m.MissionStatus}, first)
        err = h.finish(proc)
    restored = got[0]["mission_status"].monitored_ratio
    assert restored > recording.steps[0].status.monitored_ratio  # more than step 0 alone saw
    assert restored >= recording.steps[-1].status.monitored_ratio - 1e-9
    assert "restored" in err
