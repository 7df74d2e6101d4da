"""The Zenoh runtime against real sessions on loopback (services/runtime/).

Every test closes its sessions (a session left open hangs the interpreter at exit); waits are
on conditions with deadlines, never bare sleeps.
"""

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common import messages as m
from common.errors import ConfigError
from common.keys import Keys
from services.runtime import (
    Node,
    ZenohConfig,
    free_tcp_port,
    install_signal_handlers,
    loopback_endpoint,
    open_session,
    zenoh_config,
)

REPO = Path(__file__).resolve().parents[1]
K1 = Keys("r1")
DEADLINE_S = 10.0


def until(predicate, timeout_s=DEADLINE_S):
    """Poll ``predicate`` until true or the deadline; returns its last value."""
    end = time.monotonic() + timeout_s
    tick = threading.Event()
    while not (ok := predicate()) and time.monotonic() < end:
        tick.wait(0.005)
    return ok


def pose(step, x_m=1.0):
    return m.Pose(stamp_s=0.1 * step, step=step, x_m=x_m, y_m=2.0, yaw_rad=0.5, v_mps=0.2, w_rps=0.0)


@pytest.fixture
def net():
    """Listener and connector configs on a fresh loopback port."""
    ep = loopback_endpoint(free_tcp_port())
    return ZenohConfig(listen=(ep,)), ZenohConfig(connect=(ep,))


@pytest.fixture
def pair(net):
    """Node "a" (listens) and node "b" (connects) of robot r1, connected and seeing each other."""
    la, lb = io.StringIO(), io.StringIO()
    with Node("a", K1, net[0], log_stream=la) as a, Node("b", K1, net[1], log_stream=lb) as b:
        watch = b.watch_liveliness()
        assert watch.wait_for(lambda s: {"a", "b"} <= s, DEADLINE_S)
        yield a, b, la, lb


def test_two_nodes_exchange_a_pose(pair):
    a, b, _, _ = pair
    rx = b.latest(K1.pose, m.Pose)
    pub = a.publisher(K1.pose, msg_type=m.Pose)
    assert pub.wait_for_subscribers(DEADLINE_S)
    pub.put(pose(7))
    got = rx.take(DEADLINE_S)
    assert got == pose(7)
    assert b.counter.get(K1.pose) == m.CounterEntry(1, 0, None)
    with pytest.raises(m.MessageError, match="takes Pose"):
        pub.put(m.CmdVel(0.0, 0, 0.0, 0.0))


def test_garbage_is_counted_and_logged_and_the_next_good_message_arrives(pair):
    a, b, _, log_b = pair
    rx = b.latest(K1.pose, m.Pose)
    q = b.queue(K1.pose, m.Pose, 10)  # shares the decode: one count per payload
    pub = a.publisher(K1.pose)
    assert pub.wait_for_subscribers(DEADLINE_S)
    a.session.put(K1.pose, b"\xc1 not msgpack")
    a.session.put(K1.pose, m.encode(m.CmdVel(0.0, 1, 0.0, 0.0)))  # valid message, wrong type
    pub.put(pose(3))
    assert rx.take(DEADLINE_S) == pose(3)
    assert q.take(DEADLINE_S) == pose(3) and len(q) == 0
    assert until(lambda: b.counter.rejected(K1.pose) == 2)
    entry = b.counter.get(K1.pose)
    assert entry.accepted == 1 and "type tag 'CmdVel'" in entry.last_error
    lines = log_b.getvalue().splitlines()
    assert len(lines) == 2 and all(ln.startswith("[b] rejected payload #") for ln in lines)
    assert "not valid msgpack" in lines[0] and K1.pose in lines[0]


def test_latest_keeps_only_the_newest_of_a_burst(pair):
    a, b, _, _ = pair
    rx = b.latest(K1.pose, m.Pose)
    pub = a.publisher(K1.pose, msg_type=m.Pose)
    assert pub.wait_for_subscribers(DEADLINE_S)
    for i in range(200):
        pub.put(pose(i))
    newest = rx.wait_for(lambda p: p.step == 199, DEADLINE_S)
    assert newest == pose(199)
    assert rx.take(0.0) is None  # nothing queued behind the newest
    assert rx.peek() == pose(199)
    assert 1 <= rx.received <= 200


def test_queue_keeps_every_message_in_order(pair):
    a, b, _, _ = pair
    q = b.queue(K1.clock, m.Clock, 1000)
    pub = a.publisher(K1.clock)
    assert pub.wait_for_subscribers(DEADLINE_S)
    for i in range(300):
        pub.put(m.Clock(i, 0.05 * i))
    got = [q.take(DEADLINE_S) for _ in range(300)]
    assert [c.step for c in got] == list(range(300))
    assert q.take(0.0) is None and q.dropped == 0
    pub.put(m.Clock(300, 15.0))
    pub.put(m.Clock(301, 15.05))
    assert q.wait_for(lambda c: c.step == 301, DEADLINE_S).step == 301  # consumes 300 on the way
    assert len(q) == 0


def test_a_full_queue_drops_the_oldest_only_after_waiting(pair):
    a, b, _, log_b = pair
    q = b.queue(K1.clock, m.Clock, 5, full_wait_s=0.0)
    pub = a.publisher(K1.clock)
    assert pub.wait_for_subscribers(DEADLINE_S)
    for i in range(20):
        pub.put(m.Clock(i, 0.0))
    assert until(lambda: q.dropped == 15)
    assert [c.step for c in q.drain()] == [15, 16, 17, 18, 19]
    assert "queue on mada/r1/clock full" in log_b.getvalue()


def test_a_closing_node_disappears_from_watch_liveliness(pair, net):
    a, _, _, _ = pair
    changes = []
    watch = a.watch_liveliness(on_change=changes.append)
    with Node("planner", K1, ZenohConfig(connect=net[1].connect)):
        assert watch.wait_for(lambda s: "planner" in s, DEADLINE_S)
        assert {"a", "b", "planner"} <= watch.alive()
    assert watch.wait_for(lambda s: "planner" not in s, DEADLINE_S)
    assert watch.alive() == {"a", "b"}
    assert any("planner" in c for c in changes) and "planner" not in changes[-1]


def test_a_queryable_answers_get(pair):
    a, b, log_a, _ = pair
    free = np.eye(4, dtype=bool)
    msg = m.MapMsg.from_masks("tiny", 0.05, (1.0, -1.0), 0.0, free, ~free)
    a.queryable(K1.map, lambda: msg)
    got = b.get(K1.map, m.MapMsg, DEADLINE_S)
    assert got == msg and np.array_equal(got.free_mask(), free)
    assert b.counter.accepted(K1.map) == 1

    state = {"snap": None}
    a.queryable(K1.observed_snapshot, lambda: state["snap"])  # not available yet -> keep asking
    assert b.get(K1.observed_snapshot, m.ObservedSnapshot, 0.2) is None
    snap = m.ObservedSnapshot.from_masks(1.0, 4, free, np.zeros((4, 4), bool))
    state["snap"] = snap
    assert b.get(K1.observed_snapshot, m.ObservedSnapshot, DEADLINE_S) == snap

    def broken():
        raise RuntimeError("boom")

    a.queryable(K1.mission_config, broken)
    assert b.get(K1.mission_config, m.MissionConfigMsg, 0.2) is None
    assert "[a] queryable mada/r1/mission_config failed: RuntimeError: boom" in log_a.getvalue()


def test_a_reply_of_the_wrong_type_is_rejected_by_get(pair):
    a, b, _, _ = pair
    a.queryable(K1.map, lambda: m.Clock(0, 0.0))
    assert b.get(K1.map, m.MapMsg, 0.3) is None
    assert b.counter.rejected(K1.map) >= 1 and "type tag 'Clock'" in b.counter.last_error(K1.map)


def test_robot_namespaces_do_not_see_each_other(pair, net):
    a, b, _, _ = pair
    k2 = Keys("r2")
    rx1 = b.latest(K1.pose, m.Pose)
    rx2 = b.latest(k2.pose, m.Pose)
    p2, p1 = a.publisher(k2.pose), a.publisher(K1.pose)
    assert p1.wait_for_subscribers(DEADLINE_S) and p2.wait_for_subscribers(DEADLINE_S)
    p2.put(pose(2, x_m=2.0))
    p1.put(pose(1, x_m=1.0))  # same session, same route: delivered after the r2 message
    assert rx1.take(DEADLINE_S) == pose(1, x_m=1.0)
    assert rx2.take(DEADLINE_S) == pose(2, x_m=2.0)
    assert rx1.received == 1 and rx2.received == 1
    watch1 = a.watch_liveliness()
    with Node("a", k2, ZenohConfig(connect=net[1].connect)) as other:
        watch2 = other.watch_liveliness()
        assert watch2.wait_for(lambda s: s == {"a"}, DEADLINE_S)
        assert watch1.wait_for(lambda s: s == {"a", "b"}, DEADLINE_S)
        assert watch1.alive() == {"a", "b"}


def test_history_serves_a_late_joiner(pair):
    a, b, _, _ = pair
    pub = a.publisher(K1.mission_status, msg_type=m.MissionStatus, history=1)
    pub.put(m.MissionStatus(0.0, 0, "running", 0.1, "old"))
    pub.put(m.MissionStatus(1.0, 1, "running", 0.2, "newest"))
    late = b.latest(K1.mission_status, m.MissionStatus, history=True)
    assert late.wait_for(lambda s: s.detail == "newest", DEADLINE_S) is not None


def test_close_undeclares_everything_and_wakes_waiters(net):
    node = Node("solo", K1, net[0])
    with node:
        rx = node.latest(K1.pose, m.Pose)
        q = node.queue(K1.clock, m.Clock, 3)
        result = {}
        waiter = threading.Thread(target=lambda: result.setdefault("v", q.take(None)))
        waiter.start()
    waiter.join(DEADLINE_S)
    assert not waiter.is_alive() and result["v"] is None
    assert rx.take(5.0) is None  # closed: returns at once
    node.close()  # idempotent
    with pytest.raises(RuntimeError, match="not open"):
        node.publisher(K1.pose)


def test_zenoh_config_validation_and_file():
    with pytest.raises(ConfigError, match="mode"):
        ZenohConfig(mode="mesh")
    with pytest.raises(ConfigError, match="list of endpoints"):
        ZenohConfig(listen="tcp/127.0.0.1:7447")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="tcp/HOST:PORT"):
        ZenohConfig(connect=("127.0.0.1:7447",))
    with pytest.raises(ConfigError, match="client mode"):
        ZenohConfig(mode="client")
    with pytest.raises(ConfigError, match="does not exist"):
        ZenohConfig(config_file="/nonexistent/zenoh.json5")
    assert ZenohConfig(listen=["tcp/127.0.0.1:1"]).listen == ("tcp/127.0.0.1:1",)


def test_config_file_is_the_base_and_fields_override(tmp_path):
    port = free_tcp_port()
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", scouting: { multicast: { enabled: true } }, metadata: { name: "x" } }')
    cfg = ZenohConfig(listen=(loopback_endpoint(port),), config_file=str(f))
    conf = zenoh_config(cfg)
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("listen/endpoints")) == [loopback_endpoint(port)]
    assert json.loads(conf.get_json("metadata")) == {"name": "x"}
    with open_session(cfg) as s:
        assert not s.is_closed()


def test_sigterm_sets_the_stop_event_in_process():
    stop = threading.Event()
    before = signal.getsignal(signal.SIGTERM)
    restore = install_signal_handlers(stop)
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(DEADLINE_S)
    finally:
        restore()
    assert signal.getsignal(signal.SIGTERM) is before


CHILD = """
import sys, threading
from common.keys import Keys
from services.runtime import Node, ZenohConfig, install_signal_handlers
stop = threading.Event()
install_signal_handlers(stop)
with Node("child", Keys("r1"), ZenohConfig(connect=(sys.argv[1],))) as node:
    node.latest(Keys("r1").pose, __import__("common.messages").messages.Pose)  # a callback subscriber
    print("ready", flush=True)
    stop.wait(60)
print("bye", flush=True)
"""


def test_a_sigterm_child_exits_cleanly_and_its_token_goes(net):
    with Node("parent", K1, net[0]) as parent:
        watch = parent.watch_liveliness()
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, net[0].listen[0]], cwd=REPO, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)},
        )
        try:
            assert watch.wait_for(lambda s: "child" in s, 30.0), proc.stderr.read() if proc.poll() else ""
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=30.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == 0, err
        assert out.split() == ["ready", "bye"]
        assert watch.wait_for(lambda s: "child" not in s, DEADLINE_S)


def test_a_slow_lockstep_consumer_loses_nothing(pair):
    a, b, _, _ = pair
    q = b.queue(K1.cmd_vel, m.CmdVel, 4, full_wait_s=DEADLINE_S)
    pub = a.publisher(K1.cmd_vel, block=True)
    assert pub.wait_for_subscribers(DEADLINE_S)
    sender = threading.Thread(target=lambda: [pub.put(m.CmdVel(0.0, i, 0.1, 0.0)) for i in range(60)])
    sender.start()
    assert until(lambda: len(q) == 4)  # full: the delivering thread now waits for the consumer
    got = []
    while len(got) < 60 and (c := q.take(DEADLINE_S)) is not None:
        got.append(c.step)
        assert len(q) <= 4
    sender.join(DEADLINE_S)
    assert got == list(range(60)) and q.dropped == 0


def _listening_addresses(inodes: set[str]) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp* writes them) of this process's listening sockets."""
    out = set()
    for table in ("/proc/self/net/tcp", "/proc/self/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # LISTEN
                out.add(cols[1].split(":")[0])
    return out


def _socket_inodes() -> set[str]:
    found = set()
    for fd in Path("/proc/self/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                found.add(target[8:-1])
    return found


def test_a_peer_without_listen_endpoints_listens_on_loopback_only():
    """Issue 18 row 16: a service started as its README shows listened on every interface."""
    before = _socket_inodes()
    with Node("loopback-only", Keys("t-listen"), ZenohConfig(mode="peer")):
        addresses = _listening_addresses(_socket_inodes() - before)
    assert addresses, "the peer listens somewhere"
    assert addresses <= {"0100007F"}, addresses  # 127.0.0.1 only: no 0.0.0.0, no [::]
