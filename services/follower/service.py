"""The follower service: wraps `common.mission.follower_stage.FollowerStage` (Sec. 7.2.3).

Reads pose, path and obstacles of step k; publishes cmd_vel_k.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Sequence

from common import messages as m
from common.mission.follower_stage import FollowerStage
from services.lockstep import StepJoiner
from services.runtime import Node
from services.service_base import fetch_setup, open_service_recording, service_main

NAME = "follower"


def configure(p: argparse.ArgumentParser) -> None:
    del p  # no options of its own


def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    keys = node.keys
    net = fetch_setup(node, args.startup_timeout)
    setup, cfg = net.setup, net.setup.cfg
    stage = FollowerStage(setup.plan, robot=cfg.robot, follower=cfg.follower, dt_s=cfg.dt_s)
    pub_cmd = node.publisher(keys.cmd_vel, msg_type=m.CmdVel)
    joiner = StepJoiner(
        {
            "pose": node.queue(keys.pose, m.Pose, maxlen=256),
            "path": node.queue(keys.path, m.Path, maxlen=256),
            "obstacles": node.queue(keys.obstacles, m.Obstacles, maxlen=256),
        }
    )
    end = node.latest(keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    rec = open_service_recording(args, net.mission_id, NAME)
    cache: dict[int, m.CmdVel] = {}
    while not stop.is_set() and end.peek() is None:
        joined = joiner.next(0.25, stop=stop)
        if joined is None:
            continue
        k, msgs = joined.step, joined.msgs
        if joined.duplicate:
            cmd = cache.get(k)
        else:
            cmd = stage.update(msgs["pose"], msgs["path"], msgs["obstacles"])
            cache[k] = cmd
            cache.pop(k - 8, None)
            if rec is not None:
                import rerun as rr

                rec.set_time("step", sequence=k)
                rec.set_time("sim_time", duration=cmd.stamp_s)
                rec.log("metrics/cmd/v_mps", rr.Scalars(cmd.v_mps))
                rec.log("metrics/cmd/w_rps", rr.Scalars(cmd.w_rps))
        if cmd is not None:
            pub_cmd.put(cmd)
    if rec is not None:
        rec.flush()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
