"""Snapshot size and write / load time of the four services, in process (docs/reliability.md).

    PYTHONPATH=. python tools/snapshot_cost.py [MAP] [MAX_TIME_S] [EVERY_STEPS]

Drives the four stages of one mission (seed 0, the map's default crowd) in process and writes each
service's snapshot every EVERY_STEPS steps with `StateStore.snapshot`, then loads it again (and
restores it into a fresh state). Run against a checkout of format 2 (pickle, before issue 20) it
measures that format the same way: the numbers of the two formats come from the same steps.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import services.runtime.checkpoint as cp
from common.mission.config import MissionConfig
from common.mission.follower_stage import FollowerStage
from common.mission.perception_stage import PerceptionStage
from common.mission.planner_stage import PlannerStage
from common.mission.setup import prepare_mission
from common.mission.sim_side import SimulationSide
from services.follower.service import FollowerState
from services.perception.service import PerceptionState
from services.planner.service import PlannerState
from services.simulator.service import SimulatorState


def main(argv: list[str]) -> None:
    map_name, max_time_s, every = (argv + ["small", "60", "50"][len(argv):])[:3]
    pickled = hasattr(cp, "static_objects")  # format 2
    setup = prepare_mission(MissionConfig(map=map_name, seed=0, max_time_s=float(max_time_s)))
    c = setup.cfg
    fresh = {
        "perception": lambda: PerceptionState(
            PerceptionStage(setup.plan, setup.target, setup.perception_config())),
        "planner": lambda: PlannerState(
            PlannerStage(setup.plan, setup.target, c, visibility_range_m=setup.visibility_range_m), None),
        "follower": lambda: FollowerState(FollowerStage(setup.plan, robot=c.robot, follower=c.follower,
                                                        dt_s=c.dt_s, safety_layer=c.safety_layer)),
        "simulator": lambda: SimulatorState(SimulationSide(setup)),
    }
    states = {name: make() for name, make in fresh.items()}
    root = Path(tempfile.mkdtemp())
    kw = {"static": cp.static_objects(setup)} if pickled else {}
    fp = cp.fingerprint(c.to_json())

    def store(name: str):
        s = cp.StateStore(cp.StateConfig(root, snapshot_s=1e9), "m", name, fingerprint=fp, **kw)
        s.load()
        return s

    stores = {name: store(name) for name in states}
    writes: dict[str, list[tuple[float, int]]] = {name: [] for name in states}
    loads: dict[str, list[float]] = {name: [] for name in states}
    k = -1
    while states["simulator"].side.end_reason is None:
        sim = states["simulator"]
        s = sim.side.sense()
        k = s.pose.step
        p = states["perception"].step(k, s.scan, None)
        q = states["planner"].step(k, {"pose": s.pose, "obstacles": p.obstacles, "areas": p.areas,
                                       "observed": p.observed}, None)
        cmd = states["follower"].step(k, {"pose": s.pose, "path": q.path, "points": p.points,
                                          "people": p.obstacles})
        sim.step(cmd, q.status, [])
        if k % int(every) != int(every) - 1:
            continue
        for name, state in states.items():
            t0 = time.perf_counter()
            stores[name].snapshot(k, state if pickled else state.state())
            writes[name].append(((time.perf_counter() - t0) * 1e3, stores[name].snap_path.stat().st_size))
            stores[name].close()
            stores[name] = cp.StateStore(cp.StateConfig(root, snapshot_s=1e9), "m", name, fingerprint=fp,
                                         **kw)
            blank = fresh[name]()
            t0 = time.perf_counter()
            got = stores[name]._load_snapshot()[0]
            if not pickled:
                blank.restore(got)
            loads[name].append((time.perf_counter() - t0) * 1e3)
    print(f"format {2 if pickled else cp.SNAP_FORMAT}: {map_name}, {k + 1} steps, {setup.n_people} people")
    for name, rows in writes.items():
        ms, size = [a for a, _ in rows], [b for _, b in rows]
        print(f"  {name:11s} write ms p50 {statistics.median(ms):7.2f} max {max(ms):7.2f} | size kB median "
              f"{statistics.median(size) / 1e3:9.1f} max {max(size) / 1e3:9.1f} | load ms p50 "
              f"{statistics.median(loads[name]):6.2f} (n={len(rows)})")


if __name__ == "__main__":
    main(sys.argv[1:])
