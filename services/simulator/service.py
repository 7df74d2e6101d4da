"""The simulator service: owns the mission (config, map, truth) and drives the lockstep clock.

Step k: publish clock_k, pose_k, scan_k; wait for cmd_vel_k (follower) and mission_status_k
(planner); apply the command; check collision / time limit / planner status. A step whose
answers do not come back within `--resend` seconds is published again (every stage answers a
repeated step from its cache), so a lost sample never stalls the mission. At the end it writes
`summary.json` and `trajectory.csv` exactly as `mada mission` does.

With `--state-dir` and `--mission-id` it logs every step's answers (services/runtime/checkpoint.py):
killed and started again with the same options, it rebuilds the world (robot, people, their
random generator, the metrics) and publishes again the step it was waiting on.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from common import messages as m
from common import state_codec as sc
from common.errors import UserInputError
from common.mission.config import MissionConfig
from common.mission.setup import resolve_config, setup_from_grid
from common.mission.sim_side import SimulationSide, StepPreview
from common.mission.summary import build_summary
from services.runtime import Node, Pacer
from services.runtime.checkpoint import (
    choose_mission,
    open_store,
    pack_messages,
    resume,
    resume_joiner,
    unpack_messages,
    write_marker,
)
from services.runtime.lockstep import StepJoiner
from services.runtime.mission_host import MissionHost
from services.runtime.output_files import check_writable, write_summary, write_trajectory
from services.runtime.service_base import (
    add_state_options,
    last_step,
    open_service_recording,
    positive_seconds,
    service_main,
)
from services.runtime.service_config import ServiceConfig

NAME = "simulator"
PLANNING_SIDE = ("perception", "planner", "follower")
_STATE_VERSION = 1  # of `SimulatorState.state`


def configure(p: argparse.ArgumentParser) -> None:
    from services.runtime.mission_options import add_mission_options

    add_mission_options(p)
    p.add_argument(
        "--mission-id",
        default=os.environ.get("MADA_MISSION_ID") or None,
        help="mission id shared by every process (default: a new one; env MADA_MISSION_ID)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        default=os.environ.get("MADA_RESUME", "") == "1",
        help="with --state-dir: resume the last mission (also one stopped by Ctrl-C) instead of starting "
        "a new one (env MADA_RESUME=1)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/up"), help="folder of summary.json and trajectory.csv"
    )
    p.add_argument(
        "--wait-for",
        default=",".join(PLANNING_SIDE),
        help="services that must be alive before the first step (comma-separated)",
    )
    p.add_argument(
        "--resend", type=positive_seconds, default=2.0, help="seconds before a step is published again"
    )
    p.add_argument(
        "--cmd-timeout",
        type=positive_seconds,
        default=0.5,
        help="real-time mode: the robot stops when no command arrived for this long, s",
    )
    add_state_options(p)


@dataclass(frozen=True)
class SimulatorOptions:
    """The simulator's own options: the mission it owns, and how it drives the steps."""

    mission: MissionConfig = field(default_factory=MissionConfig)  # the mission options, unresolved
    out: Path = Path("out/up")  # folder of summary.json and trajectory.csv
    mission_id: str | None = None  # the mission id every process shares (None: a new one)
    resume: bool = False  # with --state-dir: resume the last mission instead of starting a new one
    wait_for: tuple[str, ...] = PLANNING_SIDE  # services that must be alive before the first step
    resend_s: float = 2.0  # a step with no answer after this long is published again, seconds
    cmd_timeout_s: float = 0.5  # real time: the robot stops when no command came for this long, s

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SimulatorOptions:
        """The options; the output folder is checked first (before the mission, not after it)."""
        from services.runtime.mission_options import mission_config_from_args

        check_writable(args.out, "output folder")
        return cls(
            mission=mission_config_from_args(args), out=args.out, mission_id=args.mission_id,
            resume=bool(args.resume), wait_for=tuple(s for s in args.wait_for.split(",") if s),
            resend_s=args.resend, cmd_timeout_s=args.cmd_timeout,
        )


class SimulatorState:
    """What the simulator holds between steps: the world and the planning times seen so far."""

    RECORD: ClassVar[dict[str, type]] = {"cmd": m.CmdVel, "status": m.MissionStatus}

    def __init__(self, side: SimulationSide) -> None:
        self.side = side
        self.planning_ms: dict[int, float] = {}  # per replanned step (a resent status counts once)
        self.started_unix_s = time.time()  # when the mission's first step was published
        self.started_step = side.step

    def step(
        self, cmd: m.CmdVel, status: m.MissionStatus, planning, preview: StepPreview | None = None
    ) -> None:
        for k, ms in planning:
            self.planning_ms[int(k)] = float(ms)
        self.side.advance(cmd, status, preview)

    def state(self) -> dict:
        """The snapshot (services/runtime/checkpoint.py): the side's state, the planning times, the start."""
        return {"v": _STATE_VERSION, "side": self.side.state(),
                "planning_ms": [[k, ms] for k, ms in self.planning_ms.items()],
                "started_unix_s": self.started_unix_s, "started_step": self.started_step}

    def restore(self, state: dict) -> None:
        sc.check_version(state, "simulator_state", _STATE_VERSION)
        planning = sc.sequence(state, "planning_ms", "simulator_state")
        if not all(isinstance(p, list) and len(p) == 2 and type(p[0]) is int and type(p[1]) in (int, float)
                   for p in planning):
            raise sc.StateError("simulator_state.planning_ms: expected [[step, ms], ...]")
        started_unix_s = sc.number(state, "started_unix_s", "simulator_state")
        started_step = sc.integer(state, "started_step", "simulator_state")
        self.side.restore(sc.mapping(state, "side", "simulator_state"))
        self.planning_ms = {int(k): float(ms) for k, ms in planning}
        self.started_unix_s, self.started_step = started_unix_s, started_step

    def replay(self, k: int, record: dict) -> None:
        msgs = unpack_messages(record, self.RECORD)
        if "started_unix_s" in record:
            self.started_unix_s = float(record["started_unix_s"])
        self.step(msgs["cmd"], msgs["status"], record.get("planning", ()))


def run(config: ServiceConfig[SimulatorOptions], node: Node, stop: threading.Event) -> int:
    opts = config.options
    resolved, scenario = resolve_config(opts.mission)
    setup = setup_from_grid(resolved, scenario.grid, scenario=scenario)
    state_dir = config.state_dir
    choice = choose_mission(state_dir, opts.mission_id, resume=opts.resume,
                            new_id=lambda: uuid.uuid4().hex[:12])
    mission_id = choice.mission_id
    store = open_store(config.state, mission_id, NAME, setup)
    if store is not None:
        node.log(f"{choice.why}; state in {state_dir / mission_id}")
    state, resumed = resume(store, SimulatorState(SimulationSide(setup)), node.log)
    if state_dir is not None:  # a crash from here on leaves it "running": a restart resumes it
        write_marker(state_dir, mission_id, "running")
    side = state.side
    host = MissionHost(node, mission_id, resolved, scenario.grid)
    keys = node.keys
    status_q = node.queue(keys.mission_status, m.MissionStatus, maxlen=256)
    joiner = newest = None
    if config.realtime:
        newest = (
            node.latest(keys.cmd_vel, m.CmdVel),
            status_q,  # every status: the newest ends the mission, each replanning one has its time
        )
    else:
        joiner = StepJoiner(
            {
                "cmd": node.queue(keys.cmd_vel, m.CmdVel, maxlen=256),
                "status": status_q,
                "preview": node.queue(keys.cmd_preview, m.CmdVel, maxlen=256),
            },
            required=("cmd", "status"),
            early=("preview",),  # the follower's preview of the command: step k+1 is computed meanwhile
            max_step=last_step(setup),
            on_reject=node.reject,
        )
        if resumed is not None:
            resume_joiner(joiner, resumed.last_step)

    log = None
    rec = open_service_recording(
        config, mission_id, resumed_at=resumed.last_step if resumed is not None else None, mission=resolved,
    )
    if rec is not None:
        from services.viz.rerun_log import MissionLogger

        log = MissionLogger(rec, scenario.grid)
        log.log_map()

    node.announce()
    required = set(opts.wait_for)
    watch = node.watch_liveliness()
    timeout_s = config.startup_timeout_s
    if not watch.wait_for(lambda alive: required <= alive, timeout_s=timeout_s):
        missing = sorted(required - watch.alive())
        raise UserInputError(f"services not alive after {timeout_s:.0f} s: {', '.join(missing)}")
    node.log(f"mission {mission_id}: {scenario.name}, {setup.n_people} people, start {resolved.start}")

    wall0 = time.perf_counter()
    wall_before_s = 0.0  # wall time the mission ran in earlier processes
    if resumed is None:
        state.started_unix_s = time.time()
    else:
        wall_before_s = max(0.0, time.time() - state.started_unix_s)
    steps = _Steps(state, store, node.log)
    if config.realtime:
        _run_realtime(opts, side, newest, host, steps, log, stop, node.log)
    else:
        _run_lockstep(config, side, host, joiner, steps, log, watch, stop)

    summary = build_summary(
        side,
        planning_ms=list(state.planning_ms.values()),
        wall_time_s=wall_before_s + time.perf_counter() - wall0,
        strategy=resolved.strategy,
        mission_id=mission_id,
    )
    write_trajectory(side.trajectory_array(), opts.out / "trajectory.csv")
    write_summary(summary, opts.out)  # last: a summary.json means the trajectory is there too
    host.publish_end(stamp_s=side.sim.time_s, step=side.sim.step_index, end_reason=summary["end_reason"],
                     monitored_ratio=summary["monitored_ratio"])
    if log is not None:
        log.set_time(side.sim.step_index, side.sim.time_s)
        log.log_end(summary)
    if rec is not None:
        rec.flush()
    if store is not None:
        store.close()
    if state_dir is not None:
        write_marker(state_dir, mission_id, "ended", summary["end_reason"])
    node.log(
        f"mission {mission_id} ended: {summary['end_reason']}, monitored {summary['monitored_ratio']:.3f}"
    )
    return 0


class _Steps:
    """Applies the answer of step k to the world: logged first with --state-dir (write-ahead)."""

    def __init__(self, state: SimulatorState, store, log) -> None:
        self.state = state
        self.store = store
        self.log = log

    def apply(self, k: int, cmd: m.CmdVel, status: m.MissionStatus, planning: list[tuple[int, float]],
              preview: StepPreview | None = None):
        t0 = time.perf_counter()
        if self.store is not None:
            record = pack_messages({"cmd": cmd, "status": status}) | {"planning": [list(p) for p in planning]}
            if k == self.state.started_step:
                record["started_unix_s"] = self.state.started_unix_s
            self.store.log_step(k, record)
        self.state.step(cmd, status, planning, preview)
        if self.store is not None:
            self.store.step_done(k, time.perf_counter() - t0, self.state.state, self.log)


def _log_sensed(log, side: SimulationSide, sensed, robot_radius_m: float) -> None:
    if log is None:
        return
    k = sensed.pose.step
    log.set_time(k, sensed.pose.stamp_s)
    log.log_pose(sensed.pose, robot_radius_m)
    if k % 5 == 0:
        log.log_scan(sensed.scan, sensed.pose)
    log.log_people_truth(side.sim.people())
    log.log_clearance(side.sim.person_clearance_m())


def _run_lockstep(config: ServiceConfig[SimulatorOptions], side: SimulationSide, host: MissionHost,
                  joiner: StepJoiner, steps: _Steps, log, watch, stop) -> None:
    """Step k+1 starts only once the command and the status of step k have arrived; a step with no
    answer within ``resend_s`` is published again (each stage answers a repeat from its cache)."""
    resend_s, step_timeout_s = config.options.resend_s, config.step_timeout_s
    radius = side.setup.cfg.robot.radius_m
    while side.end_reason is None:
        if stop.is_set():
            side.end_reason = "stopped"
            break
        sensed = side.sense()
        k = sensed.pose.step
        host.publish_step(sensed.scan, sensed.pose, sensed.clock)
        _log_sensed(log, side, sensed, radius)
        side.sim.prepare_step()  # while the planning side computes step k's command
        waited = 0.0
        preview = None
        while True:
            joined = joiner.next(resend_s, stop=stop)
            if joined is not None and joined.early:
                if joined.step == k:  # the follower's preview of the command: compute step k+1 now
                    preview = side.preview(joined.msgs["preview"])
                continue
            if joined is None:
                if stop.is_set():
                    break
                waited += resend_s
                if waited >= step_timeout_s:
                    alive = ", ".join(sorted(watch.alive())) or "none"
                    raise UserInputError(
                        f"no answer for step {k} within {step_timeout_s:.0f} s (alive: {alive})"
                    )
                host.publish_step(sensed.scan, sensed.pose, sensed.clock)
                continue
            if joined.step == k:
                break
        if joined is None:
            side.end_reason = "stopped"
            break
        status = joined.msgs["status"]
        planning = [(status.step, status.planning_ms)] if status.replanned else []
        steps.apply(k, joined.msgs["cmd"], status, planning, preview)


def _run_realtime(opts: SimulatorOptions, side: SimulationSide, newest, host: MissionHost, steps: _Steps,
                  log, stop, log_line) -> None:
    """The world runs at wall-clock speed on the newest command; no command for a while = stop."""
    cmd_rx, status_q = newest
    dt = side.setup.cfg.dt_s
    radius = side.setup.cfg.robot.radius_m
    pacer = Pacer(dt, stop)
    status = None
    while side.end_reason is None:
        if stop.is_set():
            side.end_reason = "stopped"
            break
        sensed = side.sense()
        host.publish_step(sensed.scan, sensed.pose, sensed.clock)
        _log_sensed(log, side, sensed, radius)
        skipped = pacer.wait()  # the simulated clock runs at wall speed, and never catches up
        if skipped:
            log_line(f"fell behind the wall clock by {skipped} steps ({skipped * dt:.1f} s); not running "
                     "them: the simulated time goes on from here")
        cmd = cmd_rx.peek()
        if cmd is None or cmd_rx.age_s() > opts.cmd_timeout_s:  # watchdog: commands stopped
            cmd = m.CmdVel(stamp_s=sensed.pose.stamp_s, step=sensed.pose.step, v_mps=0.0, w_rps=0.0)
        arrived = status_q.drain()
        planning = [(s.step, s.planning_ms) for s in arrived if s.replanned]
        status = arrived[-1] if arrived else status
        if status is None:
            status = m.MissionStatus(
                stamp_s=sensed.pose.stamp_s,
                step=sensed.pose.step,
                state="running",
                monitored_ratio=0.0,
                detail="",
            )
        steps.apply(sensed.pose.step, cmd, status, planning)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run, options=SimulatorOptions.from_args)
