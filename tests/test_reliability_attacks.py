"""Valid but hostile messages while the stack runs a mission (issue 18, rows 1-3).

Unlike tests/test_reliability_garbage.py, every payload here decodes: it is a well-formed message
of the right type that breaks a rule of the mission it is sent into.

- lockstep: one Scan with step 2**62 (it used to mark that step done, so every real step counted
  as a repeat and the mission stalled), and a complete planner step (pose, obstacles, areas, an
  ObservedDelta with an index beyond the map) a few steps ahead (the planner used to die with a
  ValueError). The mission must end with the summary of the undisturbed in-process run, and each
  service must report the refusals.
- real time: Scans with an older stamp and one from the future (perception used to die with
  "tracker stamps must not decrease"): the mission ends normally and perception reports them.

Four service processes against the test's own router on loopback; waits are conditions with
deadlines.
"""

from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from common import messages as m
from common.keys import Keys
from common.mission.runner import run_mission
from common.mission.summary import comparable
from services.commands.cli import build_parser
from services.commands.launcher import stop_processes
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint
from services.runtime.mission_options import mission_config_from_args

REPO_ROOT = Path(__file__).resolve().parents[1]
SERVICES = ("perception", "planner", "follower", "simulator")
DEADLINE_S = 120.0


def _scan(step: int, stamp_s: float) -> m.Scan:
    return m.Scan(stamp_s=stamp_s, step=step, angle_min_rad=-math.pi, angle_increment_rad=2 * math.pi / 720,
                  range_min_m=0.05, range_max_m=30.0, ranges_m=np.full(720, 2.0, np.float32),
                  mount_x_m=0.0, mount_y_m=0.0, mount_yaw_rad=0.0, robot_x_m=3.0, robot_y_m=4.0,
                  robot_yaw_rad=0.0)


def _planner_step(step: int, n_cells: int) -> dict[str, m.Message]:
    """A complete planner input of ``step``; its observed delta points beyond the map."""
    t = step * 0.1
    none_f, none_i = np.zeros(0), np.zeros(0, np.int64)
    return {
        "pose": m.Pose(stamp_s=t, step=step, x_m=3.0, y_m=4.0, yaw_rad=0.0, v_mps=0.0, w_rps=0.0),
        "obstacles": m.Obstacles(stamp_s=t, step=step, track_ids=none_i, positions_xy=none_f.reshape(0, 2),
                                 velocities_xy=none_f.reshape(0, 2), radii_m=none_f,
                                 visible=np.zeros(0, bool),
                                 alive=np.zeros(0, bool), points_xy=none_f.reshape(0, 2)),
        "dynamic_areas": m.DynamicAreas(stamp_s=t, step=step, area_ids=none_i, dense=np.zeros(0, bool),
                                        density=none_f, n_obstacles=none_i, area_cells=none_i, polygons=(),
                                        cells=()),
        "observed": m.ObservedDelta(stamp_s=t, step=step, cells_flat=np.array([0, n_cells + 5], np.int64),
                                    discarded_flat=none_i, observed_count=1, target_count=n_cells),
    }


class Stack:
    """The four services as processes against this test's router node."""

    def __init__(self, tmp: Path, robot: str, mission: list[str], extra: list[str]) -> None:
        self.tmp, self.keys, self.mission, self.extra = tmp, Keys(robot), mission, extra
        self.endpoint = loopback_endpoint(free_tcp_port())
        self.node = Node("attacker", self.keys, ZenohConfig(mode="router", listen=(self.endpoint,)))
        self.procs: dict[str, subprocess.Popen] = {}
        self.out = tmp / "out"

    def __enter__(self) -> Stack:
        self.node.open()
        self.watch = self.node.watch_liveliness()
        self.clock = self.node.latest(self.keys.clock, m.Clock)
        for name in SERVICES:
            argv = [sys.executable, "-m", f"services.{name}", "--robot", self.keys.robot, "--connect",
                    self.endpoint, "--no-rrd", *self.extra]
            if name == "simulator":
                argv += [*self.mission, "--out", str(self.out)]
            with open(self.tmp / f"{name}.stderr", "w") as err:
                self.procs[name] = subprocess.Popen(argv, cwd=REPO_ROOT, stdout=subprocess.DEVNULL,
                                                    stderr=err)
        return self

    def __exit__(self, *exc) -> None:
        stop_processes(self.procs.values(), grace_s=5.0)
        self.node.close()

    def wait_step(self, k: int) -> int:
        clock = self.clock.wait_for(lambda c: c.step >= k, timeout_s=DEADLINE_S)
        assert clock is not None, f"the mission did not reach step {k}"
        return clock.step

    def finish(self) -> dict[str, str]:
        code = self.procs["simulator"].wait(timeout=DEADLINE_S)
        for p in self.procs.values():  # the others end on their own once the mission has ended
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=30)
        err = {name: (self.tmp / f"{name}.stderr").read_text() for name in SERVICES}
        assert code == 0, err["simulator"]
        for name, p in self.procs.items():
            assert p.returncode == 0, f"{name} exited with {p.returncode}: {err[name]}"
        return err


def test_a_step_far_ahead_and_indices_beyond_the_map_leave_a_lockstep_mission_unchanged(tmp_path):
    mission = ["--map", "small", "--seed", "1", "--max-time", "12"]
    cfg = mission_config_from_args(build_parser().parse_args(["mission", *mission]))
    reference = run_mission(cfg).summary
    with Stack(tmp_path, "t-attack-lockstep", mission, ["--step-timeout", "20"]) as stack:
        pubs = {key: stack.node.publisher(getattr(stack.keys, key)) for key in
                ("scan", "pose", "obstacles", "dynamic_areas", "observed")}
        k = stack.wait_step(20)
        pubs["scan"].put(_scan(2**62, 1e9))  # row 1: a valid scan of a step far beyond the mission
        ahead = k + 3
        n_cells = 219 * 313 * 10  # more than the cells of `small`
        for key, msg in _planner_step(ahead, n_cells).items():  # row 2, ahead of the stack
            pubs[key].put(msg)
        k = stack.wait_step(k + 10)
        for key, msg in _planner_step(k + 2, n_cells).items():
            pubs[key].put(msg)
        err = stack.finish()
    summary = json.loads((stack.out / "summary.json").read_text())
    assert comparable(summary) == comparable(reference)
    assert "beyond the mission's last step" in err["perception"], err["perception"]
    assert "outside the" in err["planner"] and "map" in err["planner"], err["planner"]
    assert "Traceback" not in "".join(err.values())


def test_stale_and_future_scans_do_not_stop_a_real_time_mission(tmp_path):
    mission = ["--map", "small", "--seed", "1", "--max-time", "8"]
    with Stack(tmp_path, "t-attack-rt", mission, ["--realtime"]) as stack:
        pub = stack.node.publisher(stack.keys.scan)
        k = stack.wait_step(15)
        for i in range(5):  # row 3: an older stamp than the scans perception has processed
            pub.put(_scan(k, 0.1 * i))
        # and one far in the future, which must not hold it back; real-time perception reads the
        # latest scan only, so a forged one can be superseded by the simulator's next before it is
        # read (more often on a loaded machine): it is sent on five steps
        for j in range(5):
            pub.put(_scan(k, 1e6))
            stack.wait_step(k + 2 * (j + 1))
        stack.wait_step(k + 20)
        for i in range(5):
            pub.put(_scan(k, 0.1 * i))
        err = stack.finish()
    summary = json.loads((stack.out / "summary.json").read_text())
    assert summary["end_reason"] == "timeout"
    assert "is not newer than the last one processed" in err["perception"], err["perception"]
    assert "ahead of the clock" in err["perception"], err["perception"]
    assert "Traceback" not in "".join(err.values())
