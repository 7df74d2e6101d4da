"""Garbage on every key while the lockstep stack runs a mission (issue 6, item 3).

The four services run as processes against the test's own router; once they are alive, a thread
of the test publishes a few hundred malformed payloads on EVERY key of the robot namespace (random
bytes, msgpack of the wrong shape, a valid message of another type, a message of the right type
with a wrong schema version, NaN in fields, huge declared sizes) and answers the map and
mission_config queries with garbage too. Decoding refuses all of it, so the mission ends with the
same summary as the in-process run of the same seed (lockstep makes both deterministic), and each
service's stderr reports the rejected payloads on the keys it reads. A sim_status that says
"complete" with a wrong schema version must not end the mission.
"""

from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import msgpack
import numpy as np

from common import messages as m
from common.keys import Keys
from common.mission.runner import run_mission
from common.mission.summary import comparable
from services.commands.cli import build_parser
from services.commands.launcher import stop_processes
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint
from services.runtime.mission_options import mission_config_from_args

REPO_ROOT = Path(__file__).resolve().parents[1]
MISSION = ["--map", "small", "--seed", "1", "--max-time", "20"]
SERVICES = ("perception", "planner", "follower", "simulator")
MIN_ROUNDS = 200  # garbage rounds (one payload per key each) while the mission runs
GARBAGE_PERIOD_S = 0.002


def _keys_of(keys: Keys) -> dict[str, type[m.Message]]:
    """Every key of the namespace and the message type its readers expect."""
    return {
        keys.clock: m.Clock, keys.scan: m.Scan, keys.pose: m.Pose, keys.obstacles: m.Obstacles,
        keys.obstacle_points: m.ObstaclePoints, keys.cmd_preview: m.CmdVel,
        keys.dynamic_areas: m.DynamicAreas, keys.observed: m.ObservedDelta,
        keys.observed_snapshot: m.ObservedSnapshot, keys.goal: m.Goal, keys.path: m.Path,
        keys.cmd_vel: m.CmdVel, keys.mission_status: m.MissionStatus, keys.sim_status: m.MissionStatus,
        keys.map: m.MapMsg, keys.mission_config: m.MissionConfigMsg,
    }


# what each service subscribes to in lockstep (its stderr must report refusals there); a garbage
# map / mission_config reply is refused only when it comes before the real one, so not asserted
READS = {
    "perception": ("scan", "sim_status"),
    "planner": ("pose", "obstacles", "dynamic_areas", "observed", "sim_status"),
    "follower": ("pose", "path", "obstacle_points", "sim_status"),
    "simulator": ("cmd_vel", "cmd_preview", "mission_status"),
}


def _with_version(msg: m.Message, version: int) -> bytes:
    body = msgpack.unpackb(m.encode(msg), raw=False)
    body["v"] = version
    return msgpack.packb(body, use_bin_type=True)


def _with_nan(msg: m.Message, field: str) -> bytes:
    body = msgpack.unpackb(m.encode(msg), raw=False)
    body[field] = math.nan
    return msgpack.packb(body, use_bin_type=True)


def garbage_payloads(key: str, msg_type: type[m.Message], rng: np.random.Generator) -> list[bytes]:
    """Malformed payloads for a key whose readers expect ``msg_type``; ``decode`` refuses each."""
    name = msg_type.__name__
    cmd = m.CmdVel(stamp_s=1.0, step=3, v_mps=0.5, w_rps=0.2)
    done = m.MissionStatus(stamp_s=1.0, step=3, state="complete", monitored_ratio=1.0, detail="fake end")
    pose = m.Pose(stamp_s=1.0, step=3, x_m=1.0, y_m=1.0, yaw_rad=0.0, v_mps=0.0, w_rps=0.0)
    other = m.Clock(step=3, time_s=0.3) if msg_type is not m.Clock else cmd
    right = {m.CmdVel: cmd, m.MissionStatus: done, m.Pose: pose}.get(msg_type)
    huge_array = {"dtype": "<f8", "shape": [10**9, 2], "data": b"\x00" * 16}
    out = [
        rng.bytes(int(rng.integers(0, 64))),  # random bytes (also empty)
        rng.bytes(20_000),  # a large random payload
        msgpack.packb([1, 2, 3]),  # msgpack, but not a map
        msgpack.packb({"v": m.SCHEMA_VERSION, "type": name}),  # the right tag, no fields
        m.encode(other),  # a valid message of another type
        msgpack.packb({"v": m.SCHEMA_VERSION + 1, "type": name}),  # a future schema version
        msgpack.packb({"v": m.SCHEMA_VERSION, "type": name, "stamp_s": math.nan, "step": 1}),  # NaN, missing
        msgpack.packb({"v": m.SCHEMA_VERSION, "type": name, "positions_xy": huge_array},
                      use_bin_type=True),  # huge shape
        b"\xdd\xff\xff\xff\xff",  # a msgpack array header declaring 4 G items
        b"\xc6\x7f\xff\xff\xff",  # a msgpack bin header declaring 2 GB
    ]
    if right is not None:
        out.append(_with_version(right, m.SCHEMA_VERSION + 1))  # a perfect message, a future schema
        field = {m.CmdVel: "v_mps", m.MissionStatus: "monitored_ratio", m.Pose: "x_m"}[msg_type]
        out.append(_with_nan(right, field))  # a perfect message with one NaN
    return out


def test_every_payload_is_refused_by_decode():
    rng = np.random.default_rng(0)
    for key, msg_type in _keys_of(Keys("g")).items():
        for payload in garbage_payloads(key, msg_type, rng):
            try:
                m.decode(payload, msg_type)
            except m.MessageError:
                continue
            raise AssertionError(f"garbage accepted on {key}: {payload[:60]!r}")


class Garbage:
    """Publishes garbage on every key, round after round, and answers queries with garbage."""

    def __init__(self, node: Node, seed: int) -> None:
        self._node = node
        self._rng = np.random.default_rng(seed)
        self._pubs = {key: node.session.declare_publisher(key) for key in _keys_of(node.keys)}
        self._types = _keys_of(node.keys)
        self.rounds = 0
        self.queries = 0
        self.stop = threading.Event()
        asked = (node.keys.map, node.keys.mission_config)
        self._queryables = [node.session.declare_queryable(k, self._on_query) for k in asked]
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _on_query(self, query) -> None:
        with query:
            self.queries += 1
            query.reply(str(query.key_expr), self._rng.bytes(100))

    def _run(self) -> None:
        pools = {k: garbage_payloads(k, t, self._rng) for k, t in self._types.items()}
        while not self.stop.is_set():
            for key, pub in self._pubs.items():
                pool = pools[key]
                pub.put(pool[self.rounds % len(pool)])
            self.rounds += 1
            self.stop.wait(GARBAGE_PERIOD_S)  # the garbage rate, not a synchronisation

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self.stop.set()
        self._thread.join(timeout=10)
        for ent in (*self._queryables, *self._pubs.values()):
            ent.undeclare()


def test_garbage_on_every_key_does_not_change_the_mission(tmp_path):
    cfg = mission_config_from_args(build_parser().parse_args(["mission", *MISSION]))
    reference = run_mission(cfg).summary

    keys = Keys("garbage")
    endpoint = loopback_endpoint(free_tcp_port())
    out = tmp_path / "out"
    common = ["--robot", keys.robot, "--connect", endpoint, "--no-rrd"]
    procs: dict[str, subprocess.Popen] = {}
    logs = {name: (tmp_path / f"{name}.stderr").open("w") for name in SERVICES}
    with Node("garbage", keys, ZenohConfig(mode="router", listen=(endpoint,))) as node:
        garbage = Garbage(node, seed=7)
        watch = node.watch_liveliness()
        try:
            for name in SERVICES:
                argv = [sys.executable, "-m", f"services.{name}", *common]
                if name == "simulator":
                    argv += [*MISSION, "--out", str(out)]
                procs[name] = subprocess.Popen(
                    argv, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=logs[name]
                )
            # garbage from before the first step (the simulator waits for the others) to the end
            assert watch.wait_for(lambda a: {"perception", "planner", "follower"} <= a, timeout_s=60)
            garbage.start()
            code = procs["simulator"].wait(timeout=120)
            rounds = garbage.rounds
            for p in procs.values():  # the others end on their own once the mission has ended
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=30)
        finally:
            garbage.close()
            stop_processes(procs.values())
            for f in logs.values():
                f.close()
    err = {name: (tmp_path / f"{name}.stderr").read_text() for name in SERVICES}
    assert code == 0, err["simulator"]
    assert rounds >= MIN_ROUNDS, f"only {rounds} garbage rounds during the mission"
    assert garbage.queries >= 1  # the services' map / mission_config queries got garbage replies too
    summary = json.loads((out / "summary.json").read_text())
    assert comparable(summary) == comparable(reference)
    assert summary["end_reason"] == "timeout" and summary["steps"] == 200
    for name, leaves in READS.items():
        for leaf in leaves:
            key = f"{keys.root}/{leaf}"
            assert f"rejected payload #1 on {key}:" in err[name], f"{name} reported nothing on {key}"
        assert procs[name].returncode == 0, err[name]


