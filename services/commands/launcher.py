"""`mada up`: the mission as four separate OS processes over Zenoh on loopback.

The launcher runs a Zenoh router in its own process (listening on tcp/127.0.0.1:<port>, no
multicast), starts the simulator, perception, planner and follower services connected to it,
watches their liveliness tokens, waits for the simulator to finish the mission, then stops every
process (SIGTERM, then SIGKILL after a grace period) and reports any service that died.

With ``--realtime`` the router authenticates every session and applies the robot's ACL
(services/commands/access.py): per-run credentials in a private temporary folder, removed at the end, one
user per service, the services its clients. Lockstep keeps the plain router and loopback peers.

With ``--state-dir DIR`` (or ``MADA_STATE_DIR``) every service keeps its state in
``DIR/<mission_id>/`` (services/runtime/checkpoint.py). With ``--restart N`` (or ``MADA_RESTART=N``) a
service that dies is started again with the same options, up to N times per service, and
resumes from that state (by default ``<out>/state``, removed once the mission ended well); it is
reported by name. Without ``--restart`` a dead service stops a lockstep mission, as before.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from common import messages as m
from common.errors import UserInputError
from common.keys import Keys
from services.commands.access import RunAccess
from services.commands.cpu_latency import ENV, CpuLatencyHold, parse_latency
from services.commands.mission_cmd import live_viewer, viewer_command
from services.runtime import Node, free_tcp_port, loopback_endpoint
from services.runtime.mission_options import mission_argv
from services.runtime.output_files import OutLock, check_writable

SERVICES = ("perception", "planner", "follower", "simulator")  # the simulator last: it waits for the others


@dataclass
class UpResult:
    exit_code: int
    summary: dict | None
    died: list[str]  # services that exited with an error before the mission ended (not restarted)
    mission_id: str
    recordings: Path
    restarted: dict[str, int] = field(default_factory=dict)  # service -> times it was started again


def restart_settings(args: argparse.Namespace) -> tuple[int, Path | None, bool]:
    """(restarts per service, state dir or None, whether the state dir is the default one)."""
    restart = getattr(args, "restart", None)
    if restart is None:
        text = os.environ.get("MADA_RESTART", "").strip()
        try:
            restart = int(text) if text else 0
        except ValueError:
            raise UserInputError(f"MADA_RESTART must be a whole number, got {text!r}") from None
    if restart < 0:
        raise UserInputError(f"--restart must be >= 0, got {restart}")
    state_dir = getattr(args, "state_dir", None)
    if state_dir is None and os.environ.get("MADA_STATE_DIR"):
        state_dir = Path(os.environ["MADA_STATE_DIR"])
    default = state_dir is None and restart > 0
    if default:
        state_dir = Path(args.out) / "state"
    return restart, state_dir, default


def cpu_latency_setting(args: argparse.Namespace) -> int | None:
    """The PM QoS bound `mada up` holds: the option, else MADA_CPU_LATENCY_US, else 0 in lockstep."""
    value = getattr(args, "cpu_latency_us", None)  # an int, "off", or None (not given)
    if value is not None:
        return None if value == "off" else int(value)
    text = os.environ.get(ENV, "").strip()
    if not text:
        return None if getattr(args, "realtime", False) else 0
    try:
        return parse_latency(text)
    except ValueError as exc:
        raise UserInputError(f"{ENV} {exc}") from None


def check_before_start(args: argparse.Namespace) -> None:
    """What would make the mission fail, found before any process starts (one line, exit 2): the
    scenario and its map, the people count, the output, recordings and state folders."""
    from common.mission.setup import resolve_config
    from common.sim.people import check_people_fit
    from services.runtime.mission_options import mission_config_from_args

    check_writable(args.out, "output folder")
    if not args.no_rrd:
        check_writable(Path(args.recordings), "recordings folder")
    _, state_dir, _ = restart_settings(args)
    if state_dir is not None:
        check_writable(Path(state_dir), "state folder")
    resolved, scenario = resolve_config(mission_config_from_args(args))
    check_people_fit(scenario, int(resolved.obstacles))


def run_up(args: argparse.Namespace) -> UpResult:
    check_before_start(args)
    with OutLock(args.out), CpuLatencyHold(cpu_latency_setting(args)) as hold:
        if hold.error is not None:
            print(f"mada up: CPU idle states not limited ({hold.error}); lockstep steps run slower "
                  "(services/commands/cpu_latency.py)", file=sys.stderr, flush=True)
        return _run_up(args)


def _run_up(args: argparse.Namespace) -> UpResult:
    mission_id = uuid.uuid4().hex[:12]
    port = free_tcp_port()
    endpoint = loopback_endpoint(port)
    robot = args.robot
    restart_max, state_dir, default_state = restart_settings(args)
    # how the services join (services/commands/access.py): lockstep peers listening on loopback only; in
    # real time clients of a router with the robot's ACL, each with its own per-run user
    common = ["--robot", robot, "--connect", endpoint, "--recordings", str(args.recordings)]
    if args.no_rrd:
        common.append("--no-rrd")
    if getattr(args, "realtime", False):
        common.append("--realtime")
    if state_dir is not None:
        common += ["--state-dir", str(state_dir)]
    viewer = live_viewer(args)  # --connect URL / --spawn: every service streams to one viewer
    if viewer:
        common += ["--viewer", viewer]
    procs: dict[str, subprocess.Popen] = {}
    argvs: dict[str, list[str]] = {}
    restarted: dict[str, int] = {}
    died: list[str] = []
    lost: list[str] = []
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    access = RunAccess(robot, SERVICES, protected=getattr(args, "realtime", False))
    with access, Node("launcher", Keys(robot), access.router_config(endpoint)) as node:
        watch = node.watch_liveliness()
        for name in SERVICES:
            argv = [sys.executable, "-m", f"services.{name}", *common, *access.service_argv(name)]
            if name == "simulator":
                argv += [*mission_argv(args), "--mission-id", mission_id, "--out", str(args.out)]
            if name == "planner":
                argv += ["--figure", str(args.out / "summary.png")]
            argvs[name] = argv
            procs[name] = subprocess.Popen(argv, env=env)
        print(f"mada up: mission {mission_id} on {endpoint}; services {', '.join(SERVICES)}", flush=True)
        progress = None if getattr(args, "quiet", False) else _UpProgress(node, args.max_time, mission_id)
        ended = node.latest(node.keys.sim_status, m.MissionStatus, history=True)
        seen_alive: set[str] = set()
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            sim = procs["simulator"]
            if sim.poll() == 0:
                break  # the mission is over
            if progress is not None:
                progress.poll()
            alive = watch.alive()
            seen_alive |= set(alive) & set(SERVICES)
            for name, p in list(procs.items()):
                if p.poll() is None or p.returncode == 0 or name in died:
                    continue
                if restarted.get(name, 0) < restart_max:
                    restarted[name] = restarted.get(name, 0) + 1
                    print(f"mada up: service {name} died (exit {p.returncode}); restarting it "
                          f"({restarted[name]}/{restart_max})", file=sys.stderr, flush=True)
                    procs[name] = subprocess.Popen(argvs[name], env=env)
                    seen_alive.discard(name)
                    if name in lost:
                        lost.remove(name)
                    continue
                died.append(name)
                print(f"mada up: service {name} died (exit {p.returncode})", file=sys.stderr, flush=True)
            if "simulator" in died:
                break
            for name in sorted(seen_alive - set(alive) - set(lost)):
                lost.append(name)
                if ended.peek() is None:  # after the end of the mission the services stop: no news
                    print(f"mada up: service {name} lost its liveliness token", file=sys.stderr, flush=True)
            if died and not getattr(args, "realtime", False):
                # lockstep cannot go on without every stage: stop now rather than at the step timeout
                print(f"mada up: stopping the mission: {', '.join(died)} died", file=sys.stderr, flush=True)
                break
            watch.wait_for(lambda a, ref=frozenset(alive): a != ref, timeout_s=0.2)
        sim = procs["simulator"]
        if progress is not None:
            progress.close()
        if sim.poll() is None:
            print(f"mada up: the mission did not end within {args.timeout:.0f} s; stopping", file=sys.stderr)
        stop_processes(procs.values())
        for name, p in procs.items():
            if name == "simulator" and p.returncode not in (0, None) and name not in died:
                died.append(name)
    summary_path = args.out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() and sim.returncode == 0 else None
    if summary is not None and summary.get("mission_id") != mission_id:
        summary = None  # not this mission's (it did not write one): never report another's
    code = 0 if summary is not None and not died else 1
    if code == 0 and default_state and state_dir is not None:
        shutil.rmtree(state_dir / mission_id, ignore_errors=True)  # the mission ended: nothing to resume
    return UpResult(code, summary, died, mission_id, args.recordings / mission_id, restarted)


class _UpProgress:
    """The progress line of `mada up`, from the planner's mission status (simulated time, share)."""

    def __init__(self, node: Node, max_time_s: float, mission_id: str) -> None:
        from services.commands.progress import MissionProgress

        self._rx = node.latest(node.keys.mission_status, m.MissionStatus)
        # a line every 10 %, not one redrawn in place: the services write to the same terminal
        self._bar = MissionProgress(max_time_s, label=f"mission {mission_id}", interactive=False)
        self._started = False

    def poll(self) -> None:
        status = self._rx.peek()
        if status is not None:
            if not self._started:  # the rate is of the mission, not of the services' start-up
                self._started = True
                self._bar.restart()
            self._bar.update(status.stamp_s, status.monitored_ratio)

    def close(self) -> None:
        self.poll()
        self._bar.close()


def stop_processes(procs, grace_s: float = 10.0) -> None:
    """SIGTERM every running process, then SIGKILL those still running after ``grace_s``."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_up_command(args: argparse.Namespace) -> int:
    from services.commands.mission_cmd import print_summary

    result = run_up(args)
    if result.summary is not None:
        if not getattr(args, "quiet", False):
            from services.commands.progress import end_line

            print(end_line(result.summary), file=sys.stderr, flush=True)
        print_summary(result.summary, out=args.out)
        if not args.no_rrd:
            if getattr(args, "connect", None) or getattr(args, "spawn", False):
                print("recordings: streamed to the viewer")
            else:
                rrd = f"{result.recordings}/*.rrd"
                print(f"recordings: {rrd}  (open with: {viewer_command(rrd)})")
    if result.restarted:
        again = ", ".join(f"{name} ({n}x)" for name, n in sorted(result.restarted.items()))
        print(f"mada up: services restarted: {again}", file=sys.stderr)
    if result.died:
        print(f"mada up: services that died: {', '.join(result.died)}", file=sys.stderr)
    return result.exit_code
