"""The perception service: wraps `common.mission.perception_stage.PerceptionStage`.

Reads the scan of step k (it carries the robot pose it was taken from); publishes
obstacle_points_k first (right after detection: the follower's input), then obstacles_k,
dynamic_areas_k and observed_k. Answers
`observed_snapshot` queries (the cells seen so far) for a planner that restarts. With
`--state-dir` it logs every step and snapshots its state (services/checkpoint.py): killed and
started again, it resumes where it stopped, tracks and dynamic-area history included.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Sequence
from typing import ClassVar

from common import messages as m
from common.message_rules import StampGuard
from common.mission.perception_stage import PerceptionOutput, PerceptionStage
from services.checkpoint import open_store, pack_messages, resume, resume_joiner, unpack_messages
from services.lockstep import NewestInputs, StepJoiner
from services.runtime import Node
from services.service_base import (
    add_state_options,
    apply_snapshot,
    fetch_setup,
    fetch_snapshot,
    last_step,
    open_service_recording,
    refuse_step,
    serve_observed,
    service_main,
    stamp_guard,
    state_config_from_args,
)

NAME = "perception"
CACHE_STEPS = 8  # outputs kept to answer a resent step


def configure(p: argparse.ArgumentParser) -> None:
    add_state_options(p)


class PerceptionState:
    """What the service holds between steps: the stage, its recent outputs, the last step."""

    RECORD: ClassVar[dict[str, type]] = {"scan": m.Scan, "restored": m.ObservedSnapshot}

    def __init__(self, stage: PerceptionStage) -> None:
        self.stage = stage
        self.cache: dict[int, PerceptionOutput] = {}
        self.last = {"stamp_s": 0.0, "step": -1}  # step of the newest update
        self.restored_cells = 0  # cells the last restored snapshot added

    def step(
        self, k: int, scan: m.Scan, restored: m.ObservedSnapshot | None, on_points=None
    ) -> PerceptionOutput:
        if restored is not None:
            self.restored_cells = apply_snapshot(self.stage.observed, restored)
        out = self.stage.update(scan, on_points=on_points)
        self.last.update(stamp_s=out.observed.stamp_s, step=k)
        self.cache[k] = out
        self.cache.pop(k - CACHE_STEPS, None)
        return out

    def replay(self, k: int, record: dict) -> None:
        msgs = unpack_messages(record, self.RECORD)
        self.step(k, msgs["scan"], msgs.get("restored"))


def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    keys = node.keys
    net = fetch_setup(node, args.startup_timeout)
    setup = net.setup
    store = open_store(state_config_from_args(args), net.mission_id, NAME, setup)
    fresh = PerceptionState(PerceptionStage(setup.plan, setup.target, setup.perception_config()))
    state, resumed = resume(store, fresh, node.log)
    stage = state.stage
    lock = threading.Lock()  # the queryable runs on zenoh's thread, the update on ours
    serve_observed(node, stage.observed, lock, state.last)
    pub_points = node.publisher(keys.obstacle_points, msg_type=m.ObstaclePoints)
    pub_obs = node.publisher(keys.obstacles, msg_type=m.Obstacles)
    pub_areas = node.publisher(keys.dynamic_areas, msg_type=m.DynamicAreas)
    pub_seen = node.publisher(keys.observed, msg_type=m.ObservedDelta)
    if args.realtime:  # the newest scan: it carries the pose it was taken from
        inputs = NewestInputs({"scan": node.latest(keys.scan, m.Scan)}, trigger="scan")
    else:
        inputs = StepJoiner({"scan": node.queue(keys.scan, m.Scan, maxlen=256)},
                            max_step=last_step(setup), on_reject=node.reject)
        if resumed is not None:
            resume_joiner(inputs, resumed.last_step)
    end = node.latest(keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    log = None
    rec = open_service_recording(
        args, net.mission_id, NAME, resumed_at=resumed.last_step if resumed is not None else None,
        mission=setup.cfg,
    )
    if rec is not None:
        from services.viz.rerun_log import MissionLogger

        log = MissionLogger(rec, setup.scenario.grid)
    ask_peers = resumed is None  # a late or restarted service without stored state asks the planner
    stamps: StampGuard = stamp_guard(args)  # the tracker needs stamps that never go back
    if state.last["step"] >= 0:
        stamps.accept(state.last["stamp_s"], time.monotonic())

    while not stop.is_set() and end.peek() is None:
        joined = inputs.next(0.25, stop=stop)
        if joined is None:
            continue
        k = joined.step
        compute_s = None
        if joined.duplicate:
            out = state.cache.get(k)
        else:
            scan = joined.msgs["scan"]
            why = stamps.why_not(scan.stamp_s, time.monotonic())
            if why is not None:
                refuse_step(node, inputs, keys.scan, k, why)
                continue
            restored = None
            if ask_peers:  # on the first step: every peer's queryable is declared by then
                ask_peers = False
                restored = fetch_snapshot(node, stage.observed.target.shape, timeout_s=1.0)
            t0 = time.perf_counter()
            if store is not None:  # write-ahead: what enters the state at step k, before it does
                msgs = {"scan": scan} | ({"restored": restored} if restored is not None else {})
                store.log_step(k, pack_messages(msgs))
            try:
                with lock:  # the free-space returns go out first: the follower starts on them
                    out = state.step(k, scan, restored, on_points=pub_points.put)
            except Exception as exc:  # a message no rule foresaw: refused, the service goes on
                refuse_step(node, inputs, keys.scan, k, f"cannot be processed ({type(exc).__name__}: {exc})")
                continue
            stamps.accept(scan.stamp_s, time.monotonic())
            compute_s = time.perf_counter() - t0
            if restored is not None and state.restored_cells:
                n = state.restored_cells
                node.log(f"restored {n} observed cells from the snapshot of step {restored.step}")
        if out is None:
            continue
        if joined.duplicate:  # a resent step: its points again too
            pub_points.put(out.points)
        # obstacles before areas: in real time the planner wakes on the areas and takes the newest
        # obstacles with them. The recording after publishing, off the critical path
        pub_obs.put(out.obstacles)
        pub_areas.put(out.areas)
        pub_seen.put(out.observed)
        if log is not None and not joined.duplicate:
            log.set_time(k, out.obstacles.stamp_s)
            log.log_obstacles(out.obstacles)
            log.log_areas(out.areas)
        if store is not None and compute_s is not None:  # after publishing: the log already holds step k
            store.step_done(k, compute_s, lambda: state, node.log)
    if rec is not None:
        rec.flush()
    if store is not None:
        store.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
