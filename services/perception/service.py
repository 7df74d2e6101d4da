"""The perception service: wraps `common.mission.perception_stage.PerceptionStage`.

Reads the scan of step k (it carries the robot pose it was taken from); publishes
obstacle_points_k first (right after detection: the follower's input), then obstacles_k,
dynamic_areas_k and observed_k. Answers
`observed_snapshot` queries (the cells seen so far) for a planner that restarts. With
`--state-dir` it logs every step and snapshots its state (services/runtime/checkpoint.py): killed and
started again, it resumes where it stopped, tracks and dynamic-area history included.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Sequence
from typing import ClassVar

from common import messages as m
from common import state_codec as sc
from common.keys import Keys
from common.mission.perception_stage import PerceptionOutput, PerceptionStage
from common.mission.setup import MissionSetup
from services.runtime import Node
from services.runtime.checkpoint import pack_cache, read_last, unpack_cache, unpack_messages
from services.runtime.lockstep import NewestInputs, StepJoiner
from services.runtime.service_base import (
    add_state_options,
    apply_snapshot,
    fetch_setup,
    last_step,
    serve_observed,
    service_main,
)
from services.runtime.service_config import ServiceConfig
from services.runtime.step_service import StepService, run_steps

NAME = "perception"
CACHE_STEPS = 8  # outputs kept to answer a resent step
_STATE_VERSION = 1  # of `PerceptionState.state`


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

    def state(self) -> dict:
        """The snapshot (services/runtime/checkpoint.py): the stage's state, the recent outputs, the last
        step."""
        return {"v": _STATE_VERSION, "stage": self.stage.state(),
                "cache": pack_cache(self.cache, _encode_output),
                "last": dict(self.last), "restored_cells": self.restored_cells}

    def restore(self, state: dict) -> None:
        where = "perception_state"
        sc.check_version(state, where, _STATE_VERSION)
        cache = unpack_cache(state, where, _decode_output)
        last = read_last(state, where)
        restored = sc.integer(state, "restored_cells", where)
        self.stage.restore(sc.mapping(state, "stage", where))
        self.cache, self.restored_cells = cache, restored
        self.last.update(last)  # the same dict: the queryable holds it


def _encode_output(out: PerceptionOutput) -> list[bytes]:
    return [m.encode(out.obstacles), m.encode(out.areas), m.encode(out.observed), m.encode(out.points)]


def _decode_output(raw) -> PerceptionOutput:
    if not (isinstance(raw, list) and len(raw) == 4):
        raise m.MessageError("expected [obstacles, areas, observed, points]")
    return PerceptionOutput(m.decode(raw[0], m.Obstacles), m.decode(raw[1], m.DynamicAreas),
                            m.decode(raw[2], m.ObservedDelta), m.decode(raw[3], m.ObstaclePoints))


class PerceptionService(StepService):
    """Perception as a step service: the scan of step k in, points, obstacles, areas, cells out."""

    stamp_input = "scan"  # the tracker needs stamps that never go back
    asks_peers = True  # a late or restarted service without stored state asks the planner

    def __init__(self, setup: MissionSetup, keys: Keys) -> None:
        self.setup = setup
        self.refuse_key = self.stamp_key = keys.scan
        self.lock = threading.Lock()  # the queryable runs on zenoh's thread, the update on ours
        self.logger = None

    def fresh(self) -> PerceptionState:
        setup = self.setup
        return PerceptionState(PerceptionStage(setup.plan, setup.target, setup.perception_config()))

    def declare(self, node: Node, state: PerceptionState, *, realtime: bool):
        keys = node.keys
        serve_observed(node, state.stage.observed, self.lock, state.last)
        self.pub_points = node.publisher(keys.obstacle_points, msg_type=m.ObstaclePoints)
        self.pub_obs = node.publisher(keys.obstacles, msg_type=m.Obstacles)
        self.pub_areas = node.publisher(keys.dynamic_areas, msg_type=m.DynamicAreas)
        self.pub_seen = node.publisher(keys.observed, msg_type=m.ObservedDelta)
        if realtime:  # the newest scan: it carries the pose it was taken from
            return NewestInputs({"scan": node.latest(keys.scan, m.Scan)}, trigger="scan")
        return StepJoiner({"scan": node.queue(keys.scan, m.Scan, maxlen=256)},
                          max_step=last_step(self.setup), on_reject=node.reject)

    def resume_stamp(self, state: PerceptionState) -> float | None:
        return state.last["stamp_s"] if state.last["step"] >= 0 else None

    def step(self, state: PerceptionState, k: int, msgs: dict, restored) -> PerceptionOutput:
        with self.lock:  # the free-space returns go out first: the follower starts on them
            return state.step(k, msgs["scan"], restored, on_points=self.pub_points.put)

    def publish(self, out: PerceptionOutput, *, duplicate: bool) -> None:
        if duplicate:  # a resent step: its points again too
            self.pub_points.put(out.points)
        # obstacles before areas: in real time the planner wakes on the areas and takes the newest
        # obstacles with them. The recording after publishing, off the critical path
        self.pub_obs.put(out.obstacles)
        self.pub_areas.put(out.areas)
        self.pub_seen.put(out.observed)

    def open_log(self, rec, setup: MissionSetup) -> None:
        from services.viz.rerun_log import MissionLogger

        self.logger = MissionLogger(rec, setup.scenario.grid)

    def log(self, k: int, out: PerceptionOutput) -> None:
        self.logger.set_time(k, out.obstacles.stamp_s)
        self.logger.log_obstacles(out.obstacles)
        self.logger.log_areas(out.areas)


def run(config: ServiceConfig, node: Node, stop: threading.Event) -> int:
    net = fetch_setup(node, config.startup_timeout_s)
    return run_steps(PerceptionService(net.setup, node.keys), config, node, stop, net)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
