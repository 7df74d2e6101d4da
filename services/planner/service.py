"""The planner service: wraps `common.mission.planner_stage.PlannerStage` (Sec. 7.1, 7.2.2).

Reads pose, obstacles, dynamic areas and observed cells of step k; publishes goal_k, path_k and
mission_status_k. Logs the partitions, the graph, the goal, the path and the planning time.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common import messages as m
from common.mission.planner_stage import PlannerOutput, PlannerStage
from services.lockstep import NewestInputs, StepJoiner
from services.runtime import Node
from services.service_base import (
    fetch_setup,
    open_service_recording,
    restore_observed,
    serve_observed,
    service_main,
)

NAME = "planner"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--figure",
        type=Path,
        default=None,
        help="write the mission picture (map, seen space, path, dynamic areas) here at the end",
    )


def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    keys = node.keys
    net = fetch_setup(node, args.startup_timeout)
    setup = net.setup
    stage = PlannerStage(setup.plan, setup.target, setup.cfg, visibility_range_m=setup.visibility_range_m)
    lock, last = threading.Lock(), {"stamp_s": 0.0, "step": -1}
    restore_observed(node, stage.observed, timeout_s=1.0)  # a late join or restart resumes the mission state
    serve_observed(node, stage.observed, lock, last)
    pub_goal = node.publisher(keys.goal, msg_type=m.Goal)
    pub_path = node.publisher(keys.path, msg_type=m.Path)
    pub_status = node.publisher(keys.mission_status, msg_type=m.MissionStatus)
    observed_q = node.queue(keys.observed, m.ObservedDelta, maxlen=4096)
    if args.realtime:  # newest pose / obstacles / areas, every observed delta (none may be lost)
        inputs = NewestInputs(
            {
                "areas": node.latest(keys.dynamic_areas, m.DynamicAreas),
                "pose": node.latest(keys.pose, m.Pose),
                "obstacles": node.latest(keys.obstacles, m.Obstacles),
            },
            trigger="areas",
        )
    else:
        inputs = StepJoiner(
            {
                "pose": node.queue(keys.pose, m.Pose, maxlen=256),
                "obstacles": node.queue(keys.obstacles, m.Obstacles, maxlen=256),
                "areas": node.queue(keys.dynamic_areas, m.DynamicAreas, maxlen=256),
                "observed": observed_q,
            }
        )
    end = node.latest(keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    log = None
    rec = open_service_recording(args, net.mission_id, NAME)
    if rec is not None:
        from services.viz.rerun_log import MissionLogger

        log = MissionLogger(rec, setup.scenario.grid)
        log.log_map(setup.plan)
    cache: dict[int, PlannerOutput] = {}
    trace = _Trace() if args.figure is not None else None

    while not stop.is_set() and end.peek() is None:
        joined = inputs.next(0.25, stop=stop)
        if joined is None:
            continue
        k, msgs = joined.step, joined.msgs
        if args.realtime:
            deltas = observed_q.drain()
            arriving = sum(int(d.cells_flat.size) for d in deltas)
            if deltas and stage.observed.observed_count + arriving < deltas[-1].observed_count - 50:
                # real time: some deltas were lost (e.g. sent before this subscription was known);
                # resynchronise from the perception's snapshot
                with lock:
                    restore_observed(node, stage.observed, timeout_s=0.5)
            msgs["observed"] = (
                stage.merge_observed(deltas)
                if deltas
                else m.ObservedDelta(
                    stamp_s=msgs["areas"].stamp_s,
                    step=k,
                    cells_flat=np.zeros(0, np.int64),
                    discarded_flat=np.zeros(0, np.int64),
                    observed_count=0,
                    target_count=0,
                )
            )
        if joined.duplicate:
            out = cache.get(k)
        else:
            with lock:
                out = stage.update(msgs["pose"], msgs["obstacles"], msgs["areas"], msgs["observed"])
                last.update(stamp_s=out.status.stamp_s, step=k)
            cache[k] = out
            cache.pop(k - 8, None)
            if log is not None:
                log.set_time(k, out.status.stamp_s)
                log.log_planner(out.goal, out.path, out.status)
            if trace is not None:
                trace.add(msgs["pose"], msgs["obstacles"], msgs["areas"])
        if out is None:
            continue
        pub_goal.put(out.goal)
        pub_path.put(out.path)
        pub_status.put(out.status)
    if rec is not None:
        rec.flush()
    if trace is not None:
        trace.draw(setup, stage, args.figure)
    return 0


class _Trace:
    """What the planner saw over the mission, for the end-of-mission picture."""

    def __init__(self) -> None:
        self.poses: list[tuple[float, float]] = []
        self.people: list[np.ndarray] = []
        self.areas: m.DynamicAreas | None = None

    def add(self, pose: m.Pose, obstacles: m.Obstacles, areas: m.DynamicAreas) -> None:
        self.poses.append((pose.x_m, pose.y_m))
        self.people.append(obstacles.positions_xy[obstacles.visible])
        self.areas = areas

    def draw(self, setup, stage: PlannerStage, path: Path) -> None:
        from services.viz.figures import mission_figure

        areas = self.areas
        mission_figure(
            setup.plan,
            path,
            target=setup.target,
            observed=stage.observed.observed,
            discarded=stage.observed.discarded,
            trajectory_xy=np.asarray(self.poses, dtype=np.float64).reshape(-1, 2),
            area_polygons=list(areas.polygons) if areas is not None else [],
            area_dense=[bool(d) for d in areas.dense] if areas is not None else [],
            track_points_xy=np.vstack(self.people) if self.people else np.zeros((0, 2)),
            title=f"{setup.scenario.name} · {setup.cfg.strategy} · seen by the planner service · "
            f"monitored {100 * stage.observed.monitored_ratio:.1f} %",
        )


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
