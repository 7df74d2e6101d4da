"""The planner service: wraps `common.mission.planner_stage.PlannerStage` (Sec. 7.1, 7.2.2).

Reads pose, obstacles, dynamic areas and observed cells of step k; publishes goal_k, path_k and
mission_status_k. Logs the partitions, the graph, the goal, the path and the planning time.
With `--state-dir` it logs every step and snapshots its state (services/runtime/checkpoint.py): killed
and started again, it resumes where it stopped (tree, goal, branch, counters, path, FMM front).
"""

from __future__ import annotations

import argparse
import functools
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from common import messages as m
from common import state_codec as sc
from common.keys import Keys
from common.message_rules import check_areas, check_observed
from common.mission.planner_stage import PlannerOutput, PlannerStage
from common.mission.setup import MissionSetup
from services.runtime import Node
from services.runtime.checkpoint import pack_cache, read_last, unpack_cache, unpack_messages
from services.runtime.lockstep import NewestInputs, StepJoiner
from services.runtime.service_base import (
    add_state_options,
    apply_snapshot,
    fetch_setup,
    fetch_snapshot,
    last_step,
    serve_observed,
    service_main,
)
from services.runtime.service_config import ServiceConfig
from services.runtime.step_service import StepService, run_steps

NAME = "planner"
CACHE_STEPS = 8  # outputs kept to answer a resent step
_STATE_VERSION = 1  # of `PlannerState.state`


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--figure",
        type=Path,
        default=None,
        help="write the mission picture (map, seen space, path, dynamic areas) here at the end",
    )
    p.add_argument(
        "--observed-every", type=int, default=10,
        help="log the observed / unseen / discarded cells every N steps (a class image)",
    )
    add_state_options(p)


@dataclass(frozen=True)
class PlannerOptions:
    """The planner's own options."""

    figure: Path | None = None  # the end-of-mission picture goes here (None: none)
    observed_every: int = 10  # record the observed / unseen / discarded cells every N steps

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> PlannerOptions:
        return cls(figure=args.figure, observed_every=args.observed_every)


class PlannerState:
    """What the service holds between steps: the stage, its recent outputs, the figure's trace."""

    RECORD: ClassVar[dict[str, type]] = {
        "pose": m.Pose,
        "obstacles": m.Obstacles,
        "areas": m.DynamicAreas,
        "observed": m.ObservedDelta,
        "restored": m.ObservedSnapshot,
    }

    def __init__(self, stage: PlannerStage, trace: _Trace | None) -> None:
        self.stage = stage
        self.trace = trace
        self.cache: dict[int, PlannerOutput] = {}
        self.last = {"stamp_s": 0.0, "step": -1}  # step of the newest update
        self.restored_cells = 0  # cells the last restored snapshot added

    def step(self, k: int, msgs: dict, restored: m.ObservedSnapshot | None) -> PlannerOutput:
        if restored is not None:
            # this step's own cells first (update marks them again, a no-op), so the count is what
            # the snapshot adds: on a normal first step the perception's snapshot holds just these
            self.stage.observed.mark_observed(msgs["observed"].cells_flat)
            self.restored_cells = apply_snapshot(self.stage.observed, restored)
        out = self.stage.update(msgs["pose"], msgs["obstacles"], msgs["areas"], msgs["observed"])
        self.last.update(stamp_s=out.status.stamp_s, step=k)
        self.cache[k] = out
        self.cache.pop(k - CACHE_STEPS, None)
        if self.trace is not None:
            self.trace.add(msgs["pose"], msgs["obstacles"], msgs["areas"])
        return out

    def replay(self, k: int, record: dict) -> None:
        msgs = unpack_messages(record, self.RECORD)
        self.step(k, msgs, msgs.get("restored"))

    def state(self) -> dict:
        """The snapshot (services/runtime/checkpoint.py): the stage's state, the recent outputs, the last step
        and the figure's trace."""
        return {"v": _STATE_VERSION, "stage": self.stage.state(),
                "cache": pack_cache(self.cache, _encode_output),
                "last": dict(self.last), "restored_cells": self.restored_cells,
                "trace": None if self.trace is None else self.trace.state()}

    def restore(self, state: dict) -> None:
        where = "planner_state"
        sc.check_version(state, where, _STATE_VERSION)
        cache = unpack_cache(state, where, _decode_output)
        last = read_last(state, where)
        restored = sc.integer(state, "restored_cells", where)
        trace = state.get("trace")
        if self.trace is not None and trace is not None:
            self.trace.restore(sc.mapping(state, "trace", where))
        self.stage.restore(sc.mapping(state, "stage", where))
        self.cache, self.restored_cells = cache, restored
        self.last.update(last)  # the same dict: the queryable holds it


def _encode_output(out: PlannerOutput) -> list:
    return [m.encode(out.goal), m.encode(out.path), m.encode(out.status), out.discarded_flat]


def _decode_output(raw) -> PlannerOutput:
    ok = isinstance(raw, list) and len(raw) == 4 and isinstance(raw[3], np.ndarray)
    if not (ok and raw[3].dtype == np.int64 and raw[3].ndim == 1):
        raise m.MessageError("expected [goal, path, status, discarded cells]")
    goal, path = m.decode(raw[0], m.Goal), m.decode(raw[1], m.Path)
    return PlannerOutput(goal, path, m.decode(raw[2], m.MissionStatus), raw[3])


_RECORDED = ("pose", "obstacles", "areas", "observed")  # the inputs of a step, as logged


class PlannerService(StepService):
    """The planner as a step service: pose, obstacles, areas and cells of step k in; path, status
    and goal out."""

    stamp_input = "areas"  # the areas' stamps (perception's scans) never go back
    asks_peers = True  # a late or restarted planner without stored state asks the perception

    def __init__(self, setup: MissionSetup, keys: Keys, options: PlannerOptions) -> None:
        self.setup, self.options = setup, options
        self.stamp_key, self.refuse_key = keys.dynamic_areas, keys.pose
        self.lock = threading.Lock()  # the queryable runs on zenoh's thread, the update on ours
        self.node: Node | None = None
        self.stage: PlannerStage | None = None  # the state's stage, once declared
        self.realtime = False
        self.logger = None

    def fresh(self) -> PlannerState:
        setup = self.setup
        stage = PlannerStage(setup.plan, setup.target, setup.cfg, visibility_range_m=setup.visibility_range_m)
        return PlannerState(stage, _Trace() if self.options.figure is not None else None)

    def declare(self, node: Node, state: PlannerState, *, realtime: bool):
        keys = node.keys
        self.node, self.realtime, self.stage = node, realtime, state.stage
        serve_observed(node, state.stage.observed, self.lock, state.last)
        self.pub_goal = node.publisher(keys.goal, msg_type=m.Goal)
        self.pub_path = node.publisher(keys.path, msg_type=m.Path)
        self.pub_status = node.publisher(keys.mission_status, msg_type=m.MissionStatus)
        shape = tuple(self.setup.plan.grid.shape)  # indices of the messages must lie in the map
        self.observed_q = node.queue(keys.observed, m.ObservedDelta, maxlen=4096,
                                     check=functools.partial(check_observed, shape=shape))
        areas_check = functools.partial(check_areas, shape=shape)
        if realtime:  # newest pose / obstacles / areas, every observed delta (none may be lost)
            return NewestInputs(
                {
                    "areas": node.latest(keys.dynamic_areas, m.DynamicAreas, check=areas_check),
                    "pose": node.latest(keys.pose, m.Pose),
                    "obstacles": node.latest(keys.obstacles, m.Obstacles),
                },
                trigger="areas",
            )
        return StepJoiner(
            {
                "pose": node.queue(keys.pose, m.Pose, maxlen=256),
                "obstacles": node.queue(keys.obstacles, m.Obstacles, maxlen=256),
                "areas": node.queue(keys.dynamic_areas, m.DynamicAreas, maxlen=256, check=areas_check),
                "observed": self.observed_q,
            },
            max_step=last_step(self.setup),
            on_reject=node.reject,
        )

    def resume_stamp(self, state: PlannerState) -> float | None:
        return state.last["stamp_s"] if state.last["step"] >= 0 else None

    def gather(self, state: PlannerState, joined, restored):
        """Real time: this step's observed cells are every delta that came since the last step."""
        if not self.realtime:
            return restored
        k, msgs, stage = joined.step, joined.msgs, state.stage
        deltas = self.observed_q.drain()
        arriving = sum(int(d.cells_flat.size) for d in deltas)
        if deltas and stage.observed.observed_count + arriving < deltas[-1].observed_count - 50:
            # real time: some deltas were lost (e.g. sent before this subscription was known);
            # resynchronise from the perception's snapshot
            restored = fetch_snapshot(self.node, stage.observed.target.shape, timeout_s=0.5) or restored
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
        return restored

    def record(self, msgs: dict, restored) -> dict:
        logged = {name: msgs[name] for name in _RECORDED}
        if restored is not None:
            logged["restored"] = restored
        return logged

    def step(self, state: PlannerState, k: int, msgs: dict, restored) -> PlannerOutput:
        with self.lock:
            return state.step(k, msgs, restored)

    def publish(self, out: PlannerOutput, *, duplicate: bool) -> None:
        self.pub_path.put(out.path)  # the follower's input first; the recording after publishing
        self.pub_status.put(out.status)
        self.pub_goal.put(out.goal)

    def open_log(self, rec, setup: MissionSetup) -> None:
        from services.viz.rerun_log import MissionLogger

        self.logger = MissionLogger(rec, setup.scenario.grid)
        self.logger.log_map(setup.plan)

    def log(self, k: int, out: PlannerOutput) -> None:
        self.logger.set_time(k, out.status.stamp_s)
        self.logger.log_planner(out.goal, out.path, out.status)
        if k % self.options.observed_every == 0:
            from services.viz.rerun_log import cell_classes

            obs = self.stage.observed
            self.logger.log_cells(cell_classes(obs.target, obs.observed, obs.discarded))

    def finish(self, state: PlannerState, end: m.MissionStatus | None) -> None:
        if state.trace is not None:  # the simulator's end of the mission (its state is the end reason)
            collided = end is not None and end.state == "collision"
            state.trace.draw(self.setup, state.stage, self.options.figure, collided=collided)


def run(config: ServiceConfig[PlannerOptions], node: Node, stop: threading.Event) -> int:
    net = fetch_setup(node, config.startup_timeout_s)
    return run_steps(PlannerService(net.setup, node.keys, config.options), config, node, stop, net)


class _Trace:
    """What the planner saw over the mission, for the end-of-mission picture."""

    def __init__(self) -> None:
        self.poses: list[tuple[float, float]] = []
        self.people: list[np.ndarray] = []
        self.areas: m.DynamicAreas | None = None

    def state(self) -> dict:
        return {"poses": np.asarray(self.poses, dtype=np.float64).reshape(-1, 2), "people": list(self.people),
                "areas": None if self.areas is None else m.encode(self.areas)}

    def restore(self, state: dict) -> None:
        poses = sc.array(state, "poses", "planner_state.trace", np.float64, (None, 2))
        people = sc.sequence(state, "people", "planner_state.trace")
        where = "planner_state.trace.people"
        people = [sc.array({"p": p}, "p", where, np.float64, (None, 2)) for p in people]
        raw = state.get("areas")
        try:
            areas = None if raw is None else m.decode(raw, m.DynamicAreas)
        except (m.MessageError, TypeError) as exc:
            raise sc.StateError(f"planner_state.trace.areas: not valid ({exc})") from None
        self.poses, self.people, self.areas = [tuple(p) for p in poses.tolist()], people, areas

    def add(self, pose: m.Pose, obstacles: m.Obstacles, areas: m.DynamicAreas) -> None:
        self.poses.append((pose.x_m, pose.y_m))
        self.people.append(obstacles.positions_xy[obstacles.visible])
        self.areas = areas

    def draw(self, setup, stage: PlannerStage, path: Path, *, collided: bool = False) -> None:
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
            collision_xy=self.poses[-1] if collided and self.poses else None,
            title=f"{setup.scenario.name} · {setup.cfg.strategy} · seen by the planner service · "
            f"monitored {100 * stage.observed.monitored_ratio:.1f} %",
        )


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run, options=PlannerOptions.from_args)
