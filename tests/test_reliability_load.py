"""Perception and planner under 10x the nominal scan rate in real-time mode (issue 6, item 4).

Scans and poses recorded from an in-process run of the small scenario are replayed (forwards,
then backwards, so the robot never jumps) at 100 Hz, restamped with new step numbers, to the
perception and planner services started with ``--realtime``. Both work on the newest data only:
the planner's outputs keep coming, the steps it answers jump ahead (the rest is dropped, never
queued), the age of its outputs stays bounded and the services' memory stays flat.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from common import messages as m
from common.keys import Keys
from common.mission.runner import run_mission
from common.mission.setup import resolve_config
from services.commands.cli import build_parser
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint
from services.runtime.mission_options import mission_config_from_args
from services.runtime.service_base import map_msg

REPO_ROOT = Path(__file__).resolve().parents[1]
MISSION = ["--map", "small", "--seed", "1", "--max-time", "12"]
RATE_HZ = 100.0  # 10x the simulator's 10 Hz
LOAD_S = 15.0
TAIL_S = 3.0  # "at the end of the run": the last seconds of the load
MAX_LATENCY_S = 2.0
MAX_RSS_GROWTH_MB = 150.0


class _Recorder:
    """Mission observer keeping the pose and scan messages of every step."""

    def __init__(self) -> None:
        self.frames: list[tuple[m.Pose, m.Scan]] = []

    def on_setup(self, setup, mission_id) -> None:
        pass

    def on_step(self, record) -> None:
        self.frames.append((record.sensed.pose, record.sensed.scan))

    def on_end(self, summary, side) -> None:
        pass


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError(f"no VmRSS for pid {pid}")


class _Outputs:
    """Arrival time and step of every planner status (zenoh's thread appends)."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.items: list[tuple[float, int]] = []

    def add(self, sample) -> None:
        try:
            msg = m.decode(sample.payload.to_bytes(), m.MissionStatus)
        except m.MessageError:
            return
        with self.cond:
            self.items.append((time.monotonic(), int(msg.step)))
            self.cond.notify_all()

    def wait_count(self, n: int, timeout_s: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: len(self.items) >= n, timeout=timeout_s)


def test_perception_and_planner_keep_up_with_scans_at_ten_times_the_rate(tmp_path):
    cfg = mission_config_from_args(build_parser().parse_args(["mission", *MISSION]))
    recorder = _Recorder()
    run_mission(cfg, observers=(recorder,))
    frames = recorder.frames + recorder.frames[::-1]  # forwards then backwards: no teleport
    resolved, scenario = resolve_config(cfg)
    cfg_msg = m.MissionConfigMsg(mission_id="load-test", config_json=resolved.to_json())
    the_map = map_msg(scenario.grid)

    keys = Keys("load")
    endpoint = loopback_endpoint(free_tcp_port())
    common = ["--robot", keys.robot, "--connect", endpoint, "--no-rrd", "--realtime"]
    procs: dict[str, subprocess.Popen] = {}
    logs = {name: (tmp_path / f"{name}.stderr").open("w") for name in ("perception", "planner")}
    outputs = _Outputs()
    with Node("load-test", keys, ZenohConfig(mode="router", listen=(endpoint,))) as node:
        node.queryable(keys.mission_config, lambda: cfg_msg)
        node.queryable(keys.map, lambda: the_map)
        pub_pose = node.publisher(keys.pose, msg_type=m.Pose)
        pub_scan = node.publisher(keys.scan, msg_type=m.Scan)
        pub_end = node.publisher(keys.sim_status, msg_type=m.MissionStatus, history=1)
        areas = node.latest(keys.dynamic_areas, m.DynamicAreas)
        sub = node.session.declare_subscriber(keys.mission_status, outputs.add)
        watch = node.watch_liveliness()
        try:
            for name in ("perception", "planner"):
                procs[name] = subprocess.Popen(
                    [sys.executable, "-m", f"services.{name}", *common],
                    cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=logs[name],
                )
            assert watch.wait_for(lambda a: {"perception", "planner"} <= a, timeout_s=60)

            published: list[float] = []  # monotonic publish time of step i
            rss_start: dict[str, float] = {}
            period = 1.0 / RATE_HZ
            t0 = time.monotonic()
            next_t = t0
            i = 0
            while time.monotonic() - t0 < LOAD_S:
                pose, scan = frames[i % len(frames)]
                stamp = i * period
                pub_pose.put(dataclasses.replace(pose, step=i, stamp_s=stamp))
                pub_scan.put(dataclasses.replace(scan, step=i, stamp_s=stamp))
                published.append(time.monotonic())
                if not rss_start and outputs.items:  # the load phase starts with the first answer
                    rss_start = {n: _rss_mb(p.pid) for n, p in procs.items()}
                i += 1
                next_t += period
                node.closing.wait(max(0.0, next_t - time.monotonic()))  # the publishing rate
            t_end = time.monotonic()
            rss_end = {n: _rss_mb(p.pid) for n, p in procs.items()}
            n_areas = areas.received
            pub_end.put(m.MissionStatus(stamp_s=i * period, step=i, state="stopped", monitored_ratio=0.0,
                                        detail="load test over"))
            codes = {n: p.wait(timeout=30) for n, p in procs.items()}
        finally:
            sub.undeclare()
            for p in procs.values():
                if p.poll() is None:
                    p.kill()
                    p.wait()
            for f in logs.values():
                f.close()

    err = {n: (tmp_path / f"{n}.stderr").read_text() for n in procs}
    assert codes == {"perception": 0, "planner": 0}, err
    achieved_hz = len(published) / LOAD_S
    assert achieved_hz > 0.7 * RATE_HZ, f"the test published only {achieved_hz:.0f} Hz"

    items = [(t, s) for t, s in outputs.items if t <= t_end + 0.5]
    steps = np.array([s for _t, s in items])
    arrivals = np.array([t for t, _s in items])
    latency = arrivals - np.asarray(published)[steps]
    tail = arrivals >= t_end - TAIL_S
    # the planner keeps working on the newest: outputs until the end, and it skips steps
    assert tail.sum() >= 3, f"only {tail.sum()} planner outputs in the last {TAIL_S:.0f} s"
    assert np.all(np.diff(steps) >= 0), "the planner answered an older step after a newer one"
    assert len(np.unique(steps)) < len(published), "the planner answered every scan: it was not loaded"
    assert np.diff(np.unique(steps)).max() > 1, "the answered steps never jumped ahead"
    # perception may keep up at 100 Hz on an idle machine (a scan costs it ~3-5 ms): it must never
    # answer more than it was given (no duplicates, no backlog replayed); the planner above is the
    # loaded stage whose skipping is checked
    assert 0 < n_areas <= len(published), f"perception answered {n_areas} of {len(published)} scans"
    # bounded latency at the end of the run (a backlog would make it grow without bound)
    p50, p95 = np.percentile(latency[tail], [50, 95])
    assert p95 < MAX_LATENCY_S, f"latency p95 {p95:.2f} s at the end"
    growth = {n: rss_end[n] - rss_start[n] for n in procs}
    assert rss_start, "no RSS sample at the start of the load"
    assert max(growth.values()) < MAX_RSS_GROWTH_MB, (rss_start, rss_end)
    print(
        f"\nload: published {len(published)} scans at {achieved_hz:.0f} Hz; planner outputs {len(items)} "
        f"({len(np.unique(steps))} steps, largest jump {np.diff(np.unique(steps)).max()}); perception "
        f"outputs {n_areas}; latency all p50 {np.percentile(latency, 50):.3f} s p95 "
        f"{np.percentile(latency, 95):.3f} s, last {TAIL_S:.0f} s p50 {p50:.3f} s p95 {p95:.3f} s; "
        f"RSS MB start "
        f"{ {n: round(v) for n, v in rss_start.items()} } end { {n: round(v) for n, v in rss_end.items()} }"
    )
