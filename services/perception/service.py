"""The perception service: wraps `common.mission.perception_stage.PerceptionStage`.

Reads scan and pose of step k, publishes obstacles_k, dynamic_areas_k and observed_k. Answers
`observed_snapshot` queries (the cells seen so far) for a planner that restarts.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Sequence

from common import messages as m
from common.mission.perception_stage import PerceptionOutput, PerceptionStage
from services.lockstep import NewestInputs, StepJoiner
from services.runtime import Node
from services.service_base import (
    fetch_setup,
    open_service_recording,
    restore_observed,
    serve_observed,
    service_main,
)

NAME = "perception"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--observed-every", type=int, default=10, help="log the observed overlay every N steps")


def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    keys = node.keys
    net = fetch_setup(node, args.startup_timeout)
    setup = net.setup
    stage = PerceptionStage(setup.plan, setup.target, setup.perception_config())
    lock = threading.Lock()  # the queryable runs on zenoh's thread, the update on ours
    last = {"stamp_s": 0.0, "step": -1}  # step of the newest update
    restore_observed(node, stage.observed, timeout_s=1.0)  # a restart resumes from the planner's state
    serve_observed(node, stage.observed, lock, last)
    pub_obs = node.publisher(keys.obstacles, msg_type=m.Obstacles)
    pub_areas = node.publisher(keys.dynamic_areas, msg_type=m.DynamicAreas)
    pub_seen = node.publisher(keys.observed, msg_type=m.ObservedDelta)
    if args.realtime:
        inputs = NewestInputs(
            {"scan": node.latest(keys.scan, m.Scan), "pose": node.latest(keys.pose, m.Pose)}, trigger="scan"
        )
    else:
        inputs = StepJoiner(
            {
                "scan": node.queue(keys.scan, m.Scan, maxlen=256),
                "pose": node.queue(keys.pose, m.Pose, maxlen=256),
            }
        )
    end = node.latest(keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    log = None
    rec = open_service_recording(args, net.mission_id, NAME)
    if rec is not None:
        from services.viz.rerun_log import MissionLogger

        log = MissionLogger(rec, setup.scenario.grid)
    cache: dict[int, PerceptionOutput] = {}

    while not stop.is_set() and end.peek() is None:
        joined = inputs.next(0.25, stop=stop)
        if joined is None:
            continue
        k = joined.step
        if joined.duplicate:
            out = cache.get(k)
        else:
            with lock:
                out = stage.update(joined.msgs["scan"], joined.msgs["pose"])
                last.update(stamp_s=out.observed.stamp_s, step=k)
            cache[k] = out
            cache.pop(k - 8, None)
            if log is not None:
                log.set_time(k, out.obstacles.stamp_s)
                log.log_obstacles(out.obstacles)
                log.log_areas(out.areas)
                if k % args.observed_every == 0:
                    log.log_observed(stage.observed.remaining)
        if out is None:
            continue
        pub_obs.put(out.obstacles)
        pub_areas.put(out.areas)
        pub_seen.put(out.observed)
    if rec is not None:
        rec.flush()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
