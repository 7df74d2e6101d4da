"""The follower service: wraps `common.mission.follower_stage.FollowerStage` (Sec. 7.2.3).

Reads pose, path and obstacles of step k; publishes cmd_vel_k. With `--state-dir` (lockstep) it
logs every step and snapshots its state (services/checkpoint.py) and resumes after a crash; in
real-time mode its state is only the progress along the newest path, which the next path resets.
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
from services.runtime import Node
from services.service_base import add_state_options, fetch_setup, open_service_recording, service_main

NAME = "follower"
CACHE_STEPS = 8  # commands kept to answer a resent step


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--pose-timeout",
        type=float,
        default=0.5,
        help="real-time watchdog: zero velocity when the pose is older than this, s",
    )
    p.add_argument(
        "--path-timeout",
        type=float,
        default=1.0,
        help="real-time watchdog: zero velocity when the path is older than this, s",
    )
    add_state_options(p)


class FollowerState:
    """What the service holds between steps (lockstep): the stage and its recent commands."""

    RECORD: ClassVar[dict[str, type]] = {"pose": m.Pose, "path": m.Path, "obstacles": m.Obstacles}

    def __init__(self, stage: FollowerStage) -> None:
        self.stage = stage
        self.cache: dict[int, m.CmdVel] = {}

    def step(self, k: int, msgs: dict) -> m.CmdVel:
        cmd = self.stage.update(msgs["pose"], msgs["path"], msgs["obstacles"])
        self.cache[k] = cmd
        self.cache.pop(k - CACHE_STEPS, None)
        return cmd

    def replay(self, k: int, record: dict) -> None:
        self.step(k, unpack_messages(record, self.RECORD))


def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    keys = node.keys
    net = fetch_setup(node, args.startup_timeout)
    setup, cfg = net.setup, net.setup.cfg
    stage = FollowerStage(setup.plan, robot=cfg.robot, follower=cfg.follower, dt_s=cfg.dt_s)
    pub_cmd = node.publisher(keys.cmd_vel, msg_type=m.CmdVel)
    if args.realtime:
        pose_rx, path_rx = node.latest(keys.pose, m.Pose), node.latest(keys.path, m.Path)
        obs_rx = node.latest(keys.obstacles, m.Obstacles)
    else:
        joiner = StepJoiner(
            {
                "pose": node.queue(keys.pose, m.Pose, maxlen=256),
                "path": node.queue(keys.path, m.Path, maxlen=256),
                "obstacles": node.queue(keys.obstacles, m.Obstacles, maxlen=256),
            }
        )
        store = open_store(args, net.mission_id, NAME, setup)
        state, resumed = resume(store, FollowerState(stage), node.log)
        if resumed is not None:
            resume_joiner(joiner, resumed.last_step)
    end = node.latest(keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    if args.realtime:
        rec = open_service_recording(args, net.mission_id, NAME)
        watch = node.watch_liveliness()  # a planner that dies (even SIGKILL) drops its token at once
        _run_realtime(args, cfg.dt_s, stage, pub_cmd, (pose_rx, path_rx, obs_rx), watch, end, stop, rec)
        return 0
    rec = open_service_recording(
        args, net.mission_id, NAME, resumed_at=resumed.last_step if resumed is not None else None
    )
    while not stop.is_set() and end.peek() is None:
        joined = joiner.next(0.25, stop=stop)
        if joined is None:
            continue
        k, msgs = joined.step, joined.msgs
        compute_s = None
        if joined.duplicate:
            cmd = state.cache.get(k)
        else:
            t0 = time.perf_counter()
            if store is not None:  # write-ahead: the inputs of step k, before they change the state
                store.log_step(k, pack_messages(msgs))
            cmd = state.step(k, msgs)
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
    """A command every dt_s from the newest pose, path and obstacles.

    Watchdog: zero velocity when the pose or the path is stale or the planner is not alive.
    """
    pose_rx, path_rx, obs_rx = inputs
    empty = m.Obstacles(
        stamp_s=0.0,
        step=0,
        track_ids=np.zeros(0, np.int64),
        positions_xy=np.zeros((0, 2)),
        velocities_xy=np.zeros((0, 2)),
        radii_m=np.zeros(0),
        visible=np.zeros(0, bool),
        alive=np.zeros(0, bool),
        points_xy=np.zeros((0, 2)),
    )
    next_t = time.monotonic()
    while not stop.is_set() and end.peek() is None:
        pose, path = pose_rx.peek(), path_rx.peek()
        if pose is not None:
            stale = pose_rx.age_s() > args.pose_timeout or path_rx.age_s() > args.path_timeout
            if path is None or stale or "planner" not in watch.alive():
                cmd = stage.stop(pose)  # watchdog: never drive on stale data
            else:
                cmd = stage.update(pose, path, obs_rx.peek() or empty)
            pub_cmd.put(cmd)
            if rec is not None:
                _log_cmd(rec, cmd)
        next_t += dt_s
        stop.wait(max(0.0, next_t - time.monotonic()))  # the control rate, not a synchronisation
    if rec is not None:
        rec.flush()


def _log_cmd(rec, cmd: m.CmdVel) -> None:
    import rerun as rr

    rec.set_time("step", sequence=cmd.step)
    rec.set_time("sim_time", duration=cmd.stamp_s)
    rec.log("metrics/cmd/v_mps", rr.Scalars(cmd.v_mps))
    rec.log("metrics/cmd/w_rps", rr.Scalars(cmd.w_rps))


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
