"""Crash and restart: kill -9 a service mid-mission, start it again, and the mission goes on.

With `--state-dir` every service logs each step before processing it and snapshots its state
(services/runtime/checkpoint.py); a restarted one replays its log and resumes where it stopped. The
strongest check is that the whole mission is then the uninterrupted one bit for bit: the same
summary and trajectory as the in-process `run_mission` of the same configuration.

Also here: the simulator's `--cmd-timeout` stops the robot in real-time mode when commands stop.
Every wait is a condition with a deadline (the simulator's clock, liveliness tokens, queues).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from process_tools import pid_of  # tests/ is on sys.path (pytest prepend mode)
from rerun.chunk import RrdReader

from common import messages as m
from common import state_codec as sc
from common.errors import UserInputError
from common.keys import Keys
from common.mission.config import MissionConfig
from common.mission.follower_stage import FollowerStage
from common.mission.perception_stage import PerceptionStage
from common.mission.planner_stage import PlannerStage
from common.mission.runner import run_mission
from common.mission.setup import prepare_mission
from common.mission.sim_side import SimulationSide
from common.mission.summary import comparable
from services.commands.launcher import stop_processes
from services.follower.service import FollowerState
from services.perception.service import PerceptionState
from services.planner.service import PlannerState
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint
from services.runtime.checkpoint import StateConfig, StateStore, fingerprint, pack_messages, resume
from services.simulator.service import SimulatorState

MAX_TIME_S = 40.0
STEPS = int(MAX_TIME_S / 0.1)
CFG = MissionConfig(map="small", seed=3, obstacles=8, max_time_s=MAX_TIME_S)
MISSION_ARGS = ["--map", "small", "--seed", "3", "--obstacles", "8", "--max-time", str(MAX_TIME_S)]
DEADLINE_S = 90.0
SERVICES = ("perception", "planner", "follower", "simulator")


@pytest.fixture(scope="module")
def reference():
    """The uninterrupted mission, in process."""
    result = run_mission(CFG)
    assert result.summary["end_reason"] == "timeout" and result.summary["steps"] == STEPS
    return result


def _same_mission(out: Path, reference) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    assert comparable(summary) == comparable(reference.summary)
    traj = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert traj.shape == reference.trajectory.shape
    assert np.array_equal(traj, reference.trajectory)  # bit for bit
    assert summary["path_length_m"] > 1.0  # the robot really moved
    return summary


# -- in process: the log and the snapshots restore each service's state exactly -------------------
def _fresh(setup) -> dict:
    cfg = setup.cfg
    return {
        "perception": PerceptionState(PerceptionStage(setup.plan, setup.target, setup.perception_config())),
        "planner": PlannerState(
            PlannerStage(setup.plan, setup.target, cfg, visibility_range_m=setup.visibility_range_m), None
        ),
        "follower": FollowerState(
            FollowerStage(setup.plan, robot=cfg.robot, follower=cfg.follower, dt_s=cfg.dt_s)
        ),
        "simulator": SimulatorState(SimulationSide(setup)),
    }


def _stores(setup, root: Path) -> dict[str, StateStore]:
    fp = fingerprint(setup.cfg.to_json())
    cfg = StateConfig(root, snapshot_s=1e9)  # snapshots only where the test takes them
    return {name: StateStore(cfg, "m", name, fingerprint=fp) for name in SERVICES}


def _step(states: dict, stores: dict) -> tuple[int, tuple]:
    """One lockstep step as the four services do it: log the inputs, then process them."""
    sim = states["simulator"]
    s = sim.side.sense()
    k = s.pose.step
    stores["perception"].log_step(k, pack_messages({"scan": s.scan}))
    p = states["perception"].step(k, s.scan, None)
    pm = {"pose": s.pose, "obstacles": p.obstacles, "areas": p.areas, "observed": p.observed}
    stores["planner"].log_step(k, pack_messages(pm))
    q = states["planner"].step(k, pm, None)
    fm = {"pose": s.pose, "path": q.path, "points": p.points}
    stores["follower"].log_step(k, pack_messages(fm))
    c = states["follower"].step(k, fm)
    stores["simulator"].log_step(k, pack_messages({"cmd": c, "status": q.status}) | {"planning": []})
    sim.step(c, q.status, [])
    untimed = dataclasses.replace(q.status, planning_ms=0.0)  # the planning time is a measurement
    return k, (p.obstacles, p.areas, p.observed, q.goal, untimed, q.path.points_xy.tobytes(), c)


@pytest.mark.parametrize("strategy,follower", [("mada", "paper"), ("greedy", "dwa")])
def test_a_resumed_state_continues_exactly_like_the_uninterrupted_one(tmp_path, strategy, follower):
    # people in view in these first seconds: the tracks, areas and crowd state matter after each cut
    cfg = MissionConfig(map="small", seed=0, obstacles=25, max_time_s=6.0, strategy=strategy,
                        follower=follower)
    setup = prepare_mission(cfg)
    root = tmp_path / "state"
    states, stores = _fresh(setup), _stores(setup, root)
    assert all(st.load() is None for st in stores.values())
    snapshots, cuts = {20, 30}, {12: "log only", 20: "snapshot only", 33: "snapshot + log"}
    ref: dict[int, tuple] = {}
    while states["simulator"].side.end_reason is None:
        k, outs = _step(states, stores)
        ref[k] = outs
        if k in snapshots:
            for name, st in stores.items():
                st.snapshot(k, states[name].state())
        if k in cuts:  # the files as a kill -9 after step k leaves them
            shutil.copytree(root / "m", tmp_path / f"cut{k}" / "m")
    last, ref_traj = k, states["simulator"].side.trajectory_array()
    for st in stores.values():
        st.close()
    assert any(len(o[5]) for o in ref.values()), "the run must contain a path"
    assert any(o[0].visible.any() for k, o in ref.items() if k > min(cuts)), "people must be in view"

    # a new process builds its own set-up: the snapshots must not rely on the objects of this one
    setup2 = prepare_mission(cfg)
    for cut in cuts:
        stores2, states2, fresh2 = _stores(setup2, tmp_path / f"cut{cut}"), {}, _fresh(setup2)
        for name, st in stores2.items():
            states2[name], found = resume(st, fresh2[name], lambda _line: None)
            assert found is not None and found.last_step == cut
            assert found.snapshot_step == max((s for s in snapshots if s <= cut), default=-1)
        assert states2["perception"].cache[cut].obstacles == ref[cut][0]  # a resent step's answer
        assert states2["follower"].cache[cut] == ref[cut][6]
        while states2["simulator"].side.end_reason is None:
            k, outs = _step(states2, stores2)
            assert outs == ref[k], f"{cuts[cut]}: step {k} differs after resuming from step {cut}"
        assert k == last
        assert states2["simulator"].side.trajectory_array().tobytes() == ref_traj.tobytes()
        for st in stores2.values():
            st.close()


def test_a_torn_last_record_is_cut_off_and_a_foreign_state_is_refused(tmp_path):
    setup = prepare_mission(MissionConfig(map="small", seed=1, max_time_s=1.0))
    fp = fingerprint(setup.cfg.to_json())
    cfg = StateConfig(tmp_path)
    store = StateStore(cfg, "m", "follower", fingerprint=fp)
    assert store.load() is None
    for k in range(3):
        store.log_step(k, {"x": bytes([k]) * 100})
    store.close()
    size = store.wal_path.stat().st_size
    with open(store.wal_path, "ab") as f:  # a kill in the middle of the next append
        f.write(b"\x40\x00\x00\x00\x01\x02")
    again = StateStore(cfg, "m", "follower", fingerprint=fp)
    found = again.load()
    assert [k for k, _ in found.records] == [0, 1, 2]
    assert found.records[2][1] == {"x": b"\x02" * 100}
    assert again.wal_path.stat().st_size == size  # the torn record is gone; appends follow good data
    again.log_step(3, {"x": b"ok"})
    again.close()
    assert [k for k, _ in StateStore(cfg, "m", "follower", fingerprint=fp).load().records] == [
        0, 1, 2, 3]
    other = StateStore(cfg, "m", "follower", fingerprint=fingerprint("{}"))
    with pytest.raises(UserInputError, match="another mission configuration"):
        other.load()


def test_a_state_dir_that_cannot_be_used_is_one_error_line(tmp_path):
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("x")
    proc = subprocess.run(
        [sys.executable, "-m", "services.simulator", "--robot", f"t-bad-state-{os.getpid()}", "--no-rrd",
         "--state-dir", str(not_a_dir), "--mission-id", "m1", "--max-time", "1",
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=DEADLINE_S,
    )
    assert proc.returncode == 2
    errors = [ln for ln in proc.stderr.splitlines() if "error" in ln]  # (the simulator says which mission)
    assert len(errors) == 1 and "state folder" in errors[0] and "Traceback" not in proc.stderr, proc.stderr


# -- the four services over Zenoh, each killed once ---------------------------------------------
class Stack:
    """A router node (this test) and the four lockstep services as processes, with a state dir."""

    def __init__(self, tmp: Path, robot: str) -> None:
        self.tmp = tmp
        self.keys = Keys(robot)
        self.endpoint = loopback_endpoint(free_tcp_port())
        self.node = Node("restart-test", self.keys, ZenohConfig(mode="router", listen=(self.endpoint,)))
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, list[Path]] = {name: [] for name in SERVICES}
        self.out = tmp / "out"
        self.recordings = tmp / "rec"

    def __enter__(self) -> Stack:
        self.node.open()
        self.watch = self.node.watch_liveliness()
        self.clock = self.node.latest(self.keys.clock, m.Clock)
        self.status = self.node.latest(self.keys.mission_status, m.MissionStatus)
        return self

    def __exit__(self, *exc) -> None:
        stop_processes(self.procs.values(), grace_s=5.0)
        self.node.close()

    def argv(self, name: str) -> list[str]:
        argv = [sys.executable, "-m", f"services.{name}", "--robot", self.keys.robot, "--connect",
                self.endpoint, "--recordings", str(self.recordings), "--state-dir", str(self.tmp / "state"),
                "--snapshot-s", "0.02", "--startup-timeout", str(DEADLINE_S)]
        if name == "simulator":
            argv += [*MISSION_ARGS, "--mission-id", "restart1", "--out", str(self.out), "--resend", "0.5"]
        return argv

    def start(self, name: str) -> None:
        log = self.tmp / f"{name}.{len(self.logs[name])}.log"
        self.logs[name].append(log)
        with open(log, "w") as err:
            self.procs[name] = subprocess.Popen(self.argv(name), stdout=subprocess.DEVNULL, stderr=err)

    def kill(self, name: str) -> None:
        self.procs[name].send_signal(signal.SIGKILL)
        self.procs[name].wait(timeout=DEADLINE_S)
        gone = self.watch.wait_for(lambda alive: name not in alive, timeout_s=DEADLINE_S)
        assert gone, f"{name} still alive after SIGKILL"

    def wait_step(self, k: int) -> m.Clock:
        clock = self.clock.wait_for(lambda c: c.step >= k, timeout_s=DEADLINE_S)
        assert clock is not None, f"the mission did not reach step {k}"
        return clock

    def stderr(self, name: str, i: int = -1) -> str:
        return self.logs[name][i].read_text()


def test_killing_each_service_in_turn_leaves_the_mission_unchanged(tmp_path, reference):
    kills = [("perception", 60), ("planner", 130), ("follower", 200), ("simulator", 270)]
    with Stack(tmp_path, f"t-restart-{os.getpid()}") as stack:
        for name in SERVICES:
            stack.start(name)
        before: dict[str, float] = {}
        for name, k in kills:
            stack.wait_step(k)
            before[name] = stack.status.peek().monitored_ratio
            stack.kill(name)
            stack.start(name)
            if name != "simulator":
                # the mission goes on: the clock passes the step it had reached
                stack.wait_step(stack.clock.peek().step + 5)
        sim = stack.procs["simulator"]
        try:
            sim.wait(timeout=DEADLINE_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the mission did not end: {stack.stderr('simulator')}")
        assert sim.returncode == 0, stack.stderr("simulator")
        for name in SERVICES:  # every service stops cleanly at the end of the mission
            assert stack.procs[name].wait(timeout=DEADLINE_S) == 0, stack.stderr(name)
            assert "resumed from step" in stack.stderr(name, -1), stack.stderr(name, -1)
            assert "resumed from step" not in stack.stderr(name, 0)

    summary = _same_mission(stack.out, reference)
    assert all(summary["monitored_ratio"] >= r for r in before.values()), (summary["monitored_ratio"], before)
    folder = stack.recordings / "restart1"
    for name in SERVICES:  # the recording of the killed process stays readable; the new one is beside it
        chunks = RrdReader(str(folder / f"{name}.rrd")).stream().to_chunks()
        assert len(chunks) > 1, name
        assert list(folder.glob(f"{name}.resumed-*.rrd")), name


# -- mada up --restart ---------------------------------------------------------------------------


def test_mada_up_restarts_a_killed_service_and_the_mission_is_unchanged(tmp_path, reference):
    robot, out = f"t-up-restart-{os.getpid()}", tmp_path / "up"
    env = {k: v for k, v in os.environ.items() if k not in ("MADA_RESTART", "MADA_STATE_DIR")}
    up = subprocess.Popen(
        [sys.executable, "-m", "services.commands.cli", "up", *MISSION_ARGS, "--robot", robot, "--no-rrd",
         "--out", str(out), "--restart", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    try:
        line = up.stdout.readline()  # "mada up: mission <id> on tcp/127.0.0.1:<port>; ..."
        mission_id, endpoint = line.split("mission ")[1].split(" on ")[0], line.split(" on ")[1].split(";")[0]
        with Node("up-restart-test", Keys(robot), ZenohConfig(connect=(endpoint,))) as node:
            clock = node.latest(Keys(robot).clock, m.Clock)
            assert clock.wait_for(lambda c: c.step >= 100, timeout_s=DEADLINE_S) is not None
            pid = pid_of("services.planner", robot)
            assert pid is not None
            os.kill(pid, signal.SIGKILL)
            assert (out / "state" / mission_id / "planner.wal").exists()  # the default state dir
            _, err = up.communicate(timeout=2 * DEADLINE_S)
    finally:
        if up.poll() is None:
            up.kill()
            up.communicate()
    assert up.returncode == 0, err
    assert "service planner died (exit -9); restarting it (1/2)" in err
    assert "services restarted: planner (1x)" in err
    assert "[planner] resumed from step" in err
    _same_mission(out, reference)
    assert not (out / "state" / mission_id).exists()  # the mission ended well: nothing left to resume


# -- the simulator's command watchdog in real-time mode -------------------------------------------
CMD_TIMEOUT_S = 0.5
SPIN_RPS = 1.0


def test_the_simulator_stops_the_robot_when_commands_stop(tmp_path):
    """Real time: no command for --cmd-timeout s = zero velocity (the pose carries what was applied)."""
    keys = Keys(f"t-cmd-timeout-{os.getpid()}")
    endpoint = loopback_endpoint(free_tcp_port())
    with Node("cmd-timeout-test", keys, ZenohConfig(mode="router", listen=(endpoint,))) as node:
        poses = node.queue(keys.pose, m.Pose, maxlen=10_000)
        cmd_pub = node.publisher(keys.cmd_vel, msg_type=m.CmdVel)
        watch = node.watch_liveliness()
        sim = subprocess.Popen(
            [sys.executable, "-m", "services.simulator", "--robot", keys.robot, "--connect", endpoint,
             "--no-rrd", "--realtime", "--wait-for", "", "--cmd-timeout", str(CMD_TIMEOUT_S),
             "--map", "small",
             "--obstacles", "0", "--max-time", "120", "--out", str(tmp_path / "out")],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )
        try:
            assert watch.wait_for(lambda alive: "simulator" in alive, timeout_s=DEADLINE_S)
            # spin in place (never a collision) with a command every 50 ms until the robot turns at full rate
            last_cmd = time.monotonic()
            spinning = None
            deadline = time.monotonic() + DEADLINE_S
            while spinning is None and time.monotonic() < deadline:
                cmd_pub.put(m.CmdVel(stamp_s=0.0, step=0, v_mps=0.0, w_rps=SPIN_RPS))
                last_cmd = time.monotonic()
                spinning = poses.wait_for(lambda p: abs(p.w_rps - SPIN_RPS) < 1e-9, timeout_s=0.05)
            assert spinning is not None, "the robot never turned on the commands"
            for _ in range(10):  # keep commanding for 0.5 s: it keeps turning
                cmd_pub.put(m.CmdVel(stamp_s=0.0, step=0, v_mps=0.0, w_rps=SPIN_RPS))
                last_cmd = time.monotonic()
                turning = poses.wait_for(lambda p: True, timeout_s=0.05)
                assert turning is None or turning.w_rps > 0.9 * SPIN_RPS, "slowed down while commanded"
            slowing = poses.wait_for(lambda p: p.w_rps < SPIN_RPS - 1e-9, timeout_s=DEADLINE_S)
            t_slow = time.monotonic()
            stopped = poses.wait_for(lambda p: p.w_rps == 0.0 and p.v_mps == 0.0, timeout_s=DEADLINE_S)
            t_stop = time.monotonic()
            assert slowing is not None and stopped is not None, "the robot did not stop"
            assert t_slow - last_cmd >= CMD_TIMEOUT_S - 0.15, "stopped before the timeout"
            brake_s = SPIN_RPS / 3.0  # RobotConfig.alpha_rps2
            late = t_stop - last_cmd
            assert late <= CMD_TIMEOUT_S + brake_s + 0.4, f"stopped {late:.2f} s after the last command"
            later = [poses.wait_for(lambda p: True, timeout_s=2.0) for _ in range(5)]
            assert all(p is not None and p.w_rps == 0.0 for p in later), "the robot must stay stopped"
            sim.send_signal(signal.SIGTERM)
            _, err = sim.communicate(timeout=DEADLINE_S)
        finally:
            if sim.poll() is None:
                sim.kill()
                sim.communicate()
    assert sim.returncode == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["end_reason"] == "stopped" and not summary["collided"]


# -- state files that were tampered with or damaged (issue 18, rows 5 and 6) ---------------------
class _Payload:
    """A pickle that runs code when it is loaded (what an attacker drops into the state folder)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "the snapshot ran code"))


def _follower_store(tmp_path: Path, **kw) -> StateStore:
    setup = prepare_mission(MissionConfig(map="small", seed=1, max_time_s=1.0))
    return StateStore(StateConfig(tmp_path / "state", **kw), "m", "follower",
                      fingerprint=fingerprint(setup.cfg.to_json()))


def test_a_snapshot_not_signed_with_the_state_key_is_refused_before_it_is_read(tmp_path):
    import pickle

    marker = tmp_path / "pwned"
    store = _follower_store(tmp_path)
    store.folder.mkdir(parents=True)
    store.wal_path.write_bytes(b"")  # a log beside it, as a real state folder has
    store.snap_path.write_bytes(pickle.dumps({"header": {}, "step": 0, "state": _Payload(marker)}))
    with pytest.raises(UserInputError, match="not a mada snapshot"):
        _follower_store(tmp_path).load()
    # the format-3 layout with a valid-looking header but no key: the signature does not match
    good = _follower_store(tmp_path)
    good.snap_path.unlink()
    good.load()
    good.snapshot(3, {"x": 1})
    good.close()
    data = bytearray(good.snap_path.read_bytes())
    evil = pickle.dumps(_Payload(marker))
    head_end = len(data) - len(sc.pack({"x": 1}))
    good.snap_path.write_bytes(bytes(data[:head_end]) + evil)
    with pytest.raises(UserInputError, match="not signed with this machine's state key"):
        _follower_store(tmp_path).load()
    assert not marker.exists()  # (and a signed pickle is not msgpack: tests/test_checkpoint_state.py)
    # the key must live outside the state folder
    with pytest.raises(UserInputError, match="must not lie inside the state folder"):
        _follower_store(tmp_path, key_file=tmp_path / "state" / "key")


def test_a_damaged_log_or_a_missing_snapshot_is_refused_with_one_line(tmp_path):
    store = _follower_store(tmp_path)
    assert store.load() is None
    for k in range(5):
        store.log_step(k, {"x": bytes([k]) * 100})
    store.close()
    data = bytearray(store.wal_path.read_bytes())
    intact = bytes(data)
    for at in (len(data) // 2, len(data) - 30, 40):  # inside a payload, the last record, a header
        data[at] ^= 0x10
        store.wal_path.write_bytes(bytes(data))
        with pytest.raises(UserInputError, match="is damaged at byte"):
            _follower_store(tmp_path).load()
        data = bytearray(intact)
    store.wal_path.write_bytes(intact)
    again = _follower_store(tmp_path)
    assert [k for k, _ in again.load().records] == [0, 1, 2, 3, 4]
    again.snapshot(4, {"x": 4})
    again.log_step(5, {"x": b"5"})
    again.close()
    snap = again.snap_path.read_bytes()
    again.snap_path.unlink()  # the log goes on from a snapshot that is gone
    with pytest.raises(UserInputError, match="continues the snapshot of step 4, which is missing"):
        _follower_store(tmp_path).load()
    again.snap_path.write_bytes(snap)
    wal = again.wal_path.read_bytes()
    again.wal_path.unlink()
    with pytest.raises(UserInputError, match=r"step log .* is missing next to the snapshot"):
        _follower_store(tmp_path).load()
    again.wal_path.write_bytes(wal)
    found = _follower_store(tmp_path).load()
    assert (found.snapshot_step, [k for k, _ in found.records], found.state) == (4, [5], {"x": 4})


def test_a_service_on_a_damaged_log_exits_with_one_line_instead_of_resuming(tmp_path):
    """Row 6 as a process: the restarted simulator used to resume on the shortened log (exit 0, a
    different mission); now it refuses before the mission runs."""
    from common.mission.setup import resolve_config, setup_from_grid
    from services.commands.cli import build_parser
    from services.runtime.mission_options import mission_config_from_args

    args = ["--max-time", "1", "--mission-id", "m1"]
    resolved, scenario = resolve_config(mission_config_from_args(build_parser().parse_args(
        ["mission", "--max-time", "1"])))
    setup = setup_from_grid(resolved, scenario.grid, scenario=scenario)
    store = StateStore(StateConfig(tmp_path / "state"), "m1", "simulator",
                       fingerprint=fingerprint(setup.cfg.to_json()))
    store.load()
    for k in range(4):
        store.log_step(k, {"x": b"y" * 50})
    store.close()
    data = bytearray(store.wal_path.read_bytes())
    data[len(data) // 2] ^= 0x01
    store.wal_path.write_bytes(bytes(data))
    proc = subprocess.run(
        [sys.executable, "-m", "services.simulator", "--robot", f"t-damaged-{os.getpid()}", "--no-rrd",
         "--state-dir", str(tmp_path / "state"), *args, "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=DEADLINE_S,
    )
    errors = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert proc.returncode == 2, proc.stderr
    assert len(errors) == 1 and "is damaged at byte" in errors[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "summary.json").exists()
