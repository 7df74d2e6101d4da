"""The planner service: wraps `common.mission.planner_stage.PlannerStage` (Sec. 7.1, 7.2.2).

Reads pose, obstacles, dynamic areas and observed cells of step k; publishes goal_k, path_k and
mission_status_k. Logs the partitions, the graph, the goal, the path and the planning time.
With `--state-dir` it logs every step and snapshots its state (services/checkpoint.py): killed
and started again, it resumes where it stopped (tree, goal, branch, counters, path, FMM front).
"""

from __future__ import annotations

import argparse
import functools
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np

from common import messages as m
from common.message_rules import check_areas, check_observed
from common.mission.planner_stage import PlannerOutput, PlannerStage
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

NAME = "planner"
CACHE_STEPS = 8  # outputs kept to answer a resent step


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


def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    keys = node.keys
    net = fetch_setup(node, args.startup_timeout)
    setup = net.setup
    store = open_store(state_config_from_args(args), net.mission_id, NAME, setup)
    stage = PlannerStage(setup.plan, setup.target, setup.cfg, visibility_range_m=setup.visibility_range_m)
    fresh = PlannerState(stage, _Trace() if args.figure is not None else None)
    state, resumed = resume(store, fresh, node.log)
    stage = state.stage
    lock = threading.Lock()  # the queryable runs on zenoh's thread, the update on ours
    serve_observed(node, stage.observed, lock, state.last)
    pub_goal = node.publisher(keys.goal, msg_type=m.Goal)
    pub_path = node.publisher(keys.path, msg_type=m.Path)
    pub_status = node.publisher(keys.mission_status, msg_type=m.MissionStatus)
    shape = tuple(setup.plan.grid.shape)  # indices of the messages must lie in the map
    observed_q = node.queue(keys.observed, m.ObservedDelta, maxlen=4096,
                            check=functools.partial(check_observed, shape=shape))
    areas_check = functools.partial(check_areas, shape=shape)
    if args.realtime:  # newest pose / obstacles / areas, every observed delta (none may be lost)
        inputs = NewestInputs(
            {
                "areas": node.latest(keys.dynamic_areas, m.DynamicAreas, check=areas_check),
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
                "areas": node.queue(keys.dynamic_areas, m.DynamicAreas, maxlen=256, check=areas_check),
                "observed": observed_q,
            },
            max_step=last_step(setup),
            on_reject=node.reject,
        )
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
        from services.viz.rerun_log import MissionLogger, cell_classes

        log = MissionLogger(rec, setup.scenario.grid)
        log.log_map(setup.plan)
    ask_peers = resumed is None  # a late or restarted planner without stored state asks the perception
    stamps = stamp_guard(args)  # the areas' stamps (perception's scans) never go back
    if state.last["step"] >= 0:
        stamps.accept(state.last["stamp_s"], time.monotonic())

    while not stop.is_set() and end.peek() is None:
        joined = inputs.next(0.25, stop=stop)
        if joined is None:
            continue
        k, msgs = joined.step, joined.msgs
        if not joined.duplicate:
            why = stamps.why_not(msgs["areas"].stamp_s, time.monotonic())
            if why is not None:
                refuse_step(node, inputs, keys.dynamic_areas, k, why)
                continue
        restored = None
        if ask_peers and not joined.duplicate:  # first step: every peer's queryable is declared by then
            ask_peers = False
            restored = fetch_snapshot(node, stage.observed.target.shape, timeout_s=1.0)
        if args.realtime:
            deltas = observed_q.drain()
            arriving = sum(int(d.cells_flat.size) for d in deltas)
            if deltas and stage.observed.observed_count + arriving < deltas[-1].observed_count - 50:
                # real time: some deltas were lost (e.g. sent before this subscription was known);
                # resynchronise from the perception's snapshot
                restored = fetch_snapshot(node, stage.observed.target.shape, timeout_s=0.5) or restored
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
        compute_s = None
        if joined.duplicate:
            out = state.cache.get(k)
        else:
            t0 = time.perf_counter()
            if store is not None:  # write-ahead: what enters the state at step k, before it does
                logged = {name: msgs[name] for name in ("pose", "obstacles", "areas", "observed")}
                if restored is not None:
                    logged["restored"] = restored
                store.log_step(k, pack_messages(logged))
            try:
                with lock:
                    out = state.step(k, msgs, restored)
            except Exception as exc:  # a message no rule foresaw: refused, the service goes on
                refuse_step(node, inputs, keys.pose, k, f"cannot be processed ({type(exc).__name__}: {exc})")
                continue
            stamps.accept(msgs["areas"].stamp_s, time.monotonic())
            compute_s = time.perf_counter() - t0
            if restored is not None and state.restored_cells:
                n = state.restored_cells
                node.log(f"restored {n} observed cells from the snapshot of step {restored.step}")
        if out is None:
            continue
        pub_path.put(out.path)  # the follower's input first; the recording after publishing
        pub_status.put(out.status)
        pub_goal.put(out.goal)
        if log is not None and not joined.duplicate:
            log.set_time(k, out.status.stamp_s)
            log.log_planner(out.goal, out.path, out.status)
            if k % args.observed_every == 0:
                obs = stage.observed
                log.log_cells(cell_classes(obs.target, obs.observed, obs.discarded))
        if store is not None and compute_s is not None:  # after publishing: the log already holds step k
            store.step_done(k, compute_s, lambda: state, node.log)
    if rec is not None:
        rec.flush()
    if store is not None:
        store.close()
    if state.trace is not None:
        final = end.peek()  # the simulator's end of the mission (its state is the end reason)
        state.trace.draw(setup, stage, args.figure, collided=final is not None and final.state == "collision")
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
    return service_main(NAME, argv, configure, run)
