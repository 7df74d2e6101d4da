"""The follower service: wraps `common.mission.follower_stage.FollowerStage` (Sec. 7.2.3).

Reads pose, path and obstacle points of step k (and, with the safety layer on, the tracked people:
obstacles_k); publishes cmd_vel_k. In lockstep it previews
the command as soon as pose and points are in (`FollowerStage.preview`, published on cmd_preview
for the simulator) and sends it when the path of the step leaves it standing. With `--state-dir`
(lockstep) it logs every step and snapshots its state (services/runtime/checkpoint.py) and resumes after a
crash; in real-time mode its state is only the progress along the newest path, which the next
path resets.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from common import messages as m
from common import state_codec as sc
from common.keys import Keys
from common.mission.follower_stage import FollowerStage
from common.mission.setup import MissionSetup
from services.runtime import Node, Pacer
from services.runtime.checkpoint import pack_cache, unpack_cache, unpack_messages
from services.runtime.lockstep import StepJoiner
from services.runtime.service_base import (
    NetworkSetup,
    add_state_options,
    fetch_setup,
    last_step,
    open_service_recording,
    positive_seconds,
    service_main,
)
from services.runtime.service_config import ServiceConfig
from services.runtime.step_service import StepService, run_steps

NAME = "follower"
CACHE_STEPS = 8  # commands kept to answer a resent step
_STATE_VERSION = 1  # of `FollowerState.state`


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


@dataclass(frozen=True)
class FollowerOptions:
    """The follower's own options: the real-time watchdog."""

    pose_timeout_s: float = 0.5  # zero velocity when the pose is older than this, seconds
    path_timeout_s: float = 1.0  # zero velocity when the path is older than this, seconds

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> FollowerOptions:
        return cls(pose_timeout_s=args.pose_timeout, path_timeout_s=args.path_timeout)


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

    def state(self) -> dict:
        """The snapshot (services/runtime/checkpoint.py): the stage's state and the recent commands."""
        return {"v": _STATE_VERSION, "stage": self.stage.state(), "cache": pack_cache(self.cache, m.encode)}

    def restore(self, state: dict) -> None:
        sc.check_version(state, "follower_state", _STATE_VERSION)
        cache = unpack_cache(state, "follower_state", lambda raw: m.decode(raw, m.CmdVel))
        self.stage.restore(sc.mapping(state, "stage", "follower_state"))
        self.cache = cache


def _stage(setup: MissionSetup) -> FollowerStage:
    return FollowerStage.for_mission(setup.plan, setup.cfg)


class FollowerService(StepService):
    """The follower in lockstep: pose, path, points (and people) of step k in, cmd_vel_k out; the
    command previewed from pose and points (cmd_preview) while the path is on the way."""

    def __init__(self, setup: MissionSetup, keys: Keys) -> None:
        self.setup = setup
        self.refuse_key = keys.path
        self.preview: tuple | None = None  # (step, command, undo token) of the latest preview
        self.rec = None

    def fresh(self) -> FollowerState:
        return FollowerState(_stage(self.setup))

    def declare(self, node: Node, state: FollowerState, *, realtime: bool) -> StepJoiner:
        keys = node.keys
        people = ("people",) if self.setup.cfg.safety_layer else ()  # the tracks, for the safety layer
        self.pub_cmd = node.publisher(keys.cmd_vel, msg_type=m.CmdVel)
        self.pub_preview = node.publisher(keys.cmd_preview, msg_type=m.CmdVel)
        return StepJoiner(
            {
                "pose": node.queue(keys.pose, m.Pose, maxlen=256),
                "path": node.queue(keys.path, m.Path, maxlen=256),
                "points": node.queue(keys.obstacle_points, m.ObstaclePoints, maxlen=256),
            } | {name: node.queue(keys.obstacles, m.Obstacles, maxlen=256) for name in people},
            early=("pose", "points", *people),  # before the path: the preview of the command
            max_step=last_step(self.setup),
            on_reject=node.reject,
        )

    def early(self, state: FollowerState, joined) -> None:
        """Pose and obstacle points of step k, its path still on the way: preview the command."""
        msgs = joined.msgs
        if self.preview is not None:
            state.stage.undo(self.preview[2])
        cmd, token = state.stage.preview(msgs["pose"], msgs["points"], msgs.get("people"))
        self.preview = (joined.step, cmd, token)
        self.pub_preview.put(cmd)

    def step(self, state: FollowerState, k: int, msgs: dict, restored) -> m.CmdVel:
        try:
            return state.step(k, msgs, self.preview)
        finally:
            self.preview = None  # used (kept or undone), or refused with its step

    def publish(self, out: m.CmdVel, *, duplicate: bool) -> None:
        self.pub_cmd.put(out)

    def open_log(self, rec, setup: MissionSetup) -> None:
        self.rec = rec

    def log(self, k: int, out: m.CmdVel) -> None:
        _log_cmd(self.rec, out)


def run(config: ServiceConfig[FollowerOptions], node: Node, stop: threading.Event) -> int:
    net = fetch_setup(node, config.startup_timeout_s)
    if config.realtime:  # no steps: a command every dt_s from the newest data (and no state to keep)
        return _run_realtime(config, node, stop, net)
    return run_steps(FollowerService(net.setup, node.keys), config, node, stop, net)


def _run_realtime(config: ServiceConfig[FollowerOptions], node: Node, stop: threading.Event,
                  net: NetworkSetup) -> int:
    """A command every dt_s from the newest pose, path and obstacle points.

    Watchdog: zero velocity when the pose or the path is stale or the planner is not alive.
    """
    keys, cfg, opts = node.keys, net.setup.cfg, config.options
    stage = _stage(net.setup)
    pub_cmd = node.publisher(keys.cmd_vel, msg_type=m.CmdVel)
    pose_rx, path_rx = node.latest(keys.pose, m.Pose), node.latest(keys.path, m.Path)
    obs_rx = node.latest(keys.obstacle_points, m.ObstaclePoints)
    people_rx = node.latest(keys.obstacles, m.Obstacles) if cfg.safety_layer else None
    end = node.latest(keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    rec = open_service_recording(config, net.mission_id, mission=cfg)
    watch = node.watch_liveliness()  # a planner that dies (even SIGKILL) drops its token at once
    empty = m.ObstaclePoints(stamp_s=0.0, step=0, points_xy=np.zeros((0, 2)))
    pacer = Pacer(cfg.dt_s, stop)  # after a stall: the next command from the newest data, no burst
    while not stop.is_set() and end.peek() is None:
        pose, path = pose_rx.peek(), path_rx.peek()
        if pose is not None:
            stale = pose_rx.age_s() > opts.pose_timeout_s or path_rx.age_s() > opts.path_timeout_s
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
    return 0


def _log_cmd(rec, cmd: m.CmdVel) -> None:
    from services.viz.rerun_log import log_cmd

    log_cmd(rec, cmd)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run, options=FollowerOptions.from_args)
