"""The follower service: wraps `common.mission.follower_stage.FollowerStage` (Sec. 7.2.3).

Reads pose, path and obstacle points of step k (and, with the safety layer on, the tracked people:
obstacles_k); publishes cmd_vel_k. In lockstep it previews
the command as soon as pose and points are in (`FollowerStage.preview`, published on cmd_preview
for the simulator) and sends it when the path of the step leaves it standing. With `--state-dir`
(lockstep) it logs every step and snapshots its state (services/checkpoint.py) and resumes after a
crash; in real-time mode its state is only the progress along the newest path, which the next
path resets.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from common import messages as m
from common.mission.follower_stage import FollowerStage
from services.checkpoint import open_store, pack_messages, resume, resume_joiner, unpack_messages
from services.lockstep import StepJoiner
from services.runtime import Node, Pacer
from services.service_base import (
    add_state_options,
    fetch_setup,
    last_step,
    open_service_recording,
    positive_seconds,
    refuse_step,
    service_main,
    state_config_from_args,
)

NAME = "follower"
CACHE_STEPS = 8  # commands kept to answer a resent step


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--pose-timeout",
        type=positive_seconds,
        default=0.5,
        help="real-time watchdog: zero velocity when the pose is older than this, s",
    )
    p.add_argument(
        "--path-timeout",
        type=positive_seconds,
        default=1.0,
        help="real-time watchdog: zero velocity when the path is older than this, s",
    )
    add_state_options(p)


class FollowerState:
    """What the service holds between steps (lockstep): the stage and its recent commands."""

    RECORD: ClassVar[dict[str, type]] = {
        "pose": m.Pose, "path": m.Path, "points": m.ObstaclePoints, "people": m.Obstacles,  # people: layer on
    }

    def __init__(self, stage: FollowerStage) -> None:
        self.stage = stage
        self.cache: dict[int, m.CmdVel] = {}

    def step(self, k: int, msgs: dict, preview: tuple | None = None) -> m.CmdVel:
        """The command of step k; a ``preview`` (step, command, undo token) of this step made with
        the same pose and points stands when the path does not change, else it is undone."""
        if preview is not None:
            if preview[0] == k and not self.stage.path_changes(msgs["path"]):
                cmd = preview[1]  # what update gives: same path, pose and points, same state before
                self.cache[k] = cmd
                self.cache.pop(k - CACHE_STEPS, None)
                return cmd
            self.stage.undo(preview[2])
        cmd = self.stage.update(msgs["pose"], msgs["path"], msgs["points"], msgs.get("people"))
        self.cache[k] = cmd
        self.cache.pop(k - CACHE_STEPS, None)
        return cmd

    def replay(self, k: int, record: dict) -> None:
        self.step(k, unpack_messages(record, self.RECORD))


def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    keys = node.keys
    net = fetch_setup(node, args.startup_timeout)
    setup, cfg = net.setup, net.setup.cfg
    stage = FollowerStage.for_mission(setup.plan, cfg)
    people = ("people",) if cfg.safety_layer else ()  # the tracks (obstacles), for the safety layer
    pub_cmd = node.publisher(keys.cmd_vel, msg_type=m.CmdVel)
    pub_preview = None if args.realtime else node.publisher(keys.cmd_preview, msg_type=m.CmdVel)
    if args.realtime:
        pose_rx, path_rx = node.latest(keys.pose, m.Pose), node.latest(keys.path, m.Path)
        obs_rx = node.latest(keys.obstacle_points, m.ObstaclePoints)
        people_rx = node.latest(keys.obstacles, m.Obstacles) if people else None
    else:
        joiner = StepJoiner(
            {
                "pose": node.queue(keys.pose, m.Pose, maxlen=256),
                "path": node.queue(keys.path, m.Path, maxlen=256),
                "points": node.queue(keys.obstacle_points, m.ObstaclePoints, maxlen=256),
            } | {name: node.queue(keys.obstacles, m.Obstacles, maxlen=256) for name in people},
            early=("pose", "points", *people),  # before the path: the preview of the command
            max_step=last_step(setup),
            on_reject=node.reject,
        )
        store = open_store(state_config_from_args(args), net.mission_id, NAME, setup)
        state, resumed = resume(store, FollowerState(stage), node.log)
        if resumed is not None:
            resume_joiner(joiner, resumed.last_step)
    end = node.latest(keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    if args.realtime:
        rec = open_service_recording(args, net.mission_id, NAME, mission=cfg)
        watch = node.watch_liveliness()  # a planner that dies (even SIGKILL) drops its token at once
        inputs = (pose_rx, path_rx, obs_rx, people_rx)
        _run_realtime(args, cfg.dt_s, stage, pub_cmd, inputs, watch, end, stop, rec)
        return 0
    rec = open_service_recording(
        args, net.mission_id, NAME, resumed_at=resumed.last_step if resumed is not None else None,
        mission=cfg,
    )
    preview = None  # (step, command, undo token) of the latest preview
    while not stop.is_set() and end.peek() is None:
        joined = joiner.next(0.25, stop=stop)
        if joined is None:
            continue
        k, msgs = joined.step, joined.msgs
        if joined.early:  # pose and obstacle points of step k, its path still on the way
            if preview is not None:
                state.stage.undo(preview[2])
            cmd, token = state.stage.preview(msgs["pose"], msgs["points"], msgs.get("people"))
            preview = (k, cmd, token)
            pub_preview.put(cmd)
            continue
        compute_s = None
        if joined.duplicate:
            cmd = state.cache.get(k)
        else:
            t0 = time.perf_counter()
            if store is not None:  # write-ahead: the inputs of step k, before they change the state
                store.log_step(k, pack_messages(msgs))
            try:
                cmd = state.step(k, msgs, preview)
            except Exception as exc:  # a message no rule foresaw: refused, the service goes on
                refuse_step(node, joiner, keys.path, k, f"cannot be processed ({type(exc).__name__}: {exc})")
                preview = None
                continue
            preview = None
            compute_s = time.perf_counter() - t0
        if cmd is not None:
            pub_cmd.put(cmd)
            if rec is not None and not joined.duplicate:  # after publishing: off the critical path
                _log_cmd(rec, cmd)
        if store is not None and compute_s is not None:  # after publishing: the log already holds step k
            store.step_done(k, compute_s, lambda: state, node.log)
    if rec is not None:
        rec.flush()
    if store is not None:
        store.close()
    return 0


def _run_realtime(args, dt_s, stage, pub_cmd, inputs, watch, end, stop, rec) -> None:
    """A command every dt_s from the newest pose, path and obstacle points.

    Watchdog: zero velocity when the pose or the path is stale or the planner is not alive.
    """
    pose_rx, path_rx, obs_rx, people_rx = inputs
    empty = m.ObstaclePoints(stamp_s=0.0, step=0, points_xy=np.zeros((0, 2)))
    pacer = Pacer(dt_s, stop)  # after a stall: the next command from the newest data, no burst
    while not stop.is_set() and end.peek() is None:
        pose, path = pose_rx.peek(), path_rx.peek()
        if pose is not None:
            stale = pose_rx.age_s() > args.pose_timeout or path_rx.age_s() > args.path_timeout
            if path is None or stale or "planner" not in watch.alive():
                cmd = stage.stop(pose)  # watchdog: never drive on stale data
            else:
                people = people_rx.peek() if people_rx is not None else None
                cmd = stage.update(pose, path, obs_rx.peek() or empty, people)
            pub_cmd.put(cmd)
            if rec is not None:
                _log_cmd(rec, cmd)
        pacer.wait()
    if rec is not None:
        rec.flush()


def _log_cmd(rec, cmd: m.CmdVel) -> None:
    from services.viz.rerun_log import log_cmd

    log_cmd(rec, cmd)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
