"""Access control and user-password authentication of the router (issue 6, item 5).

A Python router session loads ``config/router-acl.json5`` (default deny) with a users dictionary
written in tmp_path; clients authenticate as the services. Only the follower or the operator may
put velocity commands, only the simulator or the bridge may put scans and poses, nobody may fake
another service's liveliness token, a wrong password cannot join, and the whole lockstep stack
(four client-mode services, each with its own credentials) still runs a mission through it.

Every negative check is ordered after a positive one on the same session ("a later allowed
message arrived, the earlier denied one did not"), so no test waits for something that must not
happen.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common import messages as m
from common.errors import ConfigError
from common.keys import Keys
from services.commands.access import render_acl
from services.commands.launcher import stop_processes
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint

REPO_ROOT = Path(__file__).resolve().parents[1]
ROUTER_ACL = REPO_ROOT / "config" / "router-acl.json5"
USERS = {
    name: f"{name}-secret-{i}"
    for i, name in enumerate(
        ("simulator", "bridge", "perception", "planner", "follower", "operator", "ros2dds")
    )
}
DEADLINE_S = 10.0
ROBOT = "acl"  # the robot the test router's ACL is rendered for


@contextlib.contextmanager
def _acl_router(folder: Path, robot: str = ROBOT):
    """(endpoint, the router's own session) of a router with the committed ACL rendered for ``robot``;
    one <user>.json5 credentials file per user in ``folder``. The router's own session is inside the
    router: the access control applies to the sessions that connect to it, not to this one."""
    users = folder / "zenoh_users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    endpoint = loopback_endpoint(free_tcp_port())
    conf = zenoh.Config.from_json5(render_acl(robot, users))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    for user, password in USERS.items():
        _credentials(folder / f"{user}.json5", user, password)
    with zenoh.open(conf) as session:
        yield endpoint, session


@pytest.fixture()
def acl_router(tmp_path):
    """(endpoint, folder with one <user>.json5 credentials file per user) of a running ACL router."""
    with _acl_router(tmp_path) as (endpoint, _):
        yield endpoint, tmp_path


def _credentials(path: Path, user: str, password: str) -> Path:
    path.write_text(json.dumps({"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}))
    return path


def _node(name: str, keys: Keys, endpoint: str, creds: Path, mode: str = "client") -> Node:
    return Node(name, keys, ZenohConfig(mode=mode, connect=(endpoint,), config_file=str(creds)))


def _cmd(step: int) -> m.CmdVel:
    return m.CmdVel(stamp_s=0.1 * step, step=step, v_mps=0.3, w_rps=0.0)


def _pose(step: int) -> m.Pose:
    return m.Pose(stamp_s=0.1 * step, step=step, x_m=1.0, y_m=2.0, yaw_rad=0.0, v_mps=0.0, w_rps=0.0)


def _empty_obstacles(step: int) -> m.Obstacles:
    return m.Obstacles(
        stamp_s=0.1 * step, step=step, track_ids=np.zeros(0, np.int64), positions_xy=np.zeros((0, 2)),
        velocities_xy=np.zeros((0, 2)), radii_m=np.zeros(0), visible=np.zeros(0, bool),
        alive=np.zeros(0, bool), points_xy=np.zeros((0, 2)),
    )


def test_the_committed_router_config_denies_by_default_and_requires_passwords():
    conf = json.loads(str(zenoh.Config.from_file(str(ROUTER_ACL))))
    acl = conf["access_control"]
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert conf["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/run/secrets/zenoh_users"
    assert conf["transport"]["auth"]["usrpwd"]["password"] is None  # no secret in the repository
    writers = {p["id"]: p["subjects"] for p in acl["policies"] if "write-cmd-vel" in p["rules"]}
    assert sorted(s for subs in writers.values() for s in subs) == ["follower", "operator"]


def test_only_the_follower_or_operator_reaches_the_simulator_on_cmd_vel(acl_router):
    endpoint, creds = acl_router
    keys = Keys(ROBOT)
    with (
        _node("simulator", keys, endpoint, creds / "simulator.json5") as sim,
        _node("perception", keys, endpoint, creds / "perception.json5") as per,
        _node("follower", keys, endpoint, creds / "follower.json5") as fol,
        _node("operator", keys, endpoint, creds / "operator.json5") as op,
    ):
        cmds = sim.queue(keys.cmd_vel, m.CmdVel, maxlen=100)
        obstacles = sim.queue(keys.obstacles, m.Obstacles, maxlen=100)
        rogue = per.publisher(keys.cmd_vel, msg_type=m.CmdVel)
        per_obs = per.publisher(keys.obstacles, msg_type=m.Obstacles)
        fol_cmd = fol.publisher(keys.cmd_vel, msg_type=m.CmdVel)
        op_cmd = op.publisher(keys.cmd_vel, msg_type=m.CmdVel)
        # the subscription has reached the router once a (repeated) authorised put comes through
        assert _retry_until(lambda: fol_cmd.put(_cmd(0)), cmds, lambda c: c.step == 0) is not None
        cmds.drain()
        rogue.put(_cmd(666))  # denied: perception may not command the robot
        # a later, allowed message of the same session arrives: the denied one was dropped, not late
        got_obs = _retry_until(lambda: per_obs.put(_empty_obstacles(7)), obstacles, lambda o: o.step == 7)
        assert got_obs is not None, "perception's allowed obstacles never arrived"
        fol_cmd.put(_cmd(1))
        op_cmd.put(_cmd(2))
        steps = _steps_until(cmds, 1) | _steps_until(cmds, 2)
        assert {1, 2} <= steps and 666 not in steps
        assert sim.counter.rejected(keys.cmd_vel) == 0
        # the lockstep preview of the command: the follower only (not even the operator)
        previews = sim.queue(keys.cmd_preview, m.CmdVel, maxlen=100)
        fol_prev = fol.publisher(keys.cmd_preview, msg_type=m.CmdVel)
        assert _retry_until(lambda: fol_prev.put(_cmd(3)), previews, lambda c: c.step == 3) is not None
        op.publisher(keys.cmd_preview, msg_type=m.CmdVel).put(_cmd(667))  # denied
        per.publisher(keys.cmd_preview, msg_type=m.CmdVel).put(_cmd(668))  # denied
        fol_prev.put(_cmd(4))
        steps = _steps_until(previews, 4)
        assert 4 in steps and not {667, 668} & steps


def test_a_follower_cannot_put_another_robots_cmd_vel(tmp_path):
    """The ACL is rendered for one robot: its follower commands mada/<robot>/cmd_vel only, not
    mada/<another robot>/cmd_vel, and its simulator cannot put another robot's pose. Heard by the
    router's own session (inside the router: it hears every robot)."""
    mine, other = Keys(ROBOT), Keys("other-robot")
    heard: list[tuple[str, int]] = []  # (key, step) of every sample the router delivered
    arrived = threading.Condition()

    def on_sample(sample) -> None:
        msg_type = m.CmdVel if str(sample.key_expr).endswith("cmd_vel") else m.Pose
        with arrived:
            heard.append((str(sample.key_expr), int(m.decode(sample.payload.to_bytes(), msg_type).step)))
            arrived.notify_all()

    def wait_heard(key: str, step: int, timeout_s: float) -> bool:
        with arrived:
            return arrived.wait_for(lambda: (key, step) in heard, timeout=timeout_s)

    with _acl_router(tmp_path) as (endpoint, router):
        subs = [router.declare_subscriber(k, on_sample) for k in (mine.cmd_vel, mine.pose, other.cmd_vel,
                                                                    other.pose)]
        try:
            with (
                _node("follower", mine, endpoint, tmp_path / "follower.json5") as fol,
                _node("simulator", mine, endpoint, tmp_path / "simulator.json5") as sim,
            ):
                own = fol.publisher(mine.cmd_vel, msg_type=m.CmdVel)
                # the follower's own command reaches the router (repeated until its routes are known)
                deadline = time.monotonic() + DEADLINE_S
                while not wait_heard(mine.cmd_vel, 0, 0.1) and time.monotonic() < deadline:
                    own.put(_cmd(0))
                own_pose = sim.publisher(mine.pose, msg_type=m.Pose)
                while not wait_heard(mine.pose, 0, 0.1) and time.monotonic() < deadline:
                    own_pose.put(_pose(0))
                assert (mine.cmd_vel, 0) in heard and (mine.pose, 0) in heard, heard
                fol.publisher(other.cmd_vel, msg_type=m.CmdVel).put(_cmd(666))  # denied
                sim.publisher(other.pose, msg_type=m.Pose).put(_pose(13))  # denied
                fol.session.put(other.cmd_vel, m.encode(_cmd(667)))  # denied, without a declared publisher
                own.put(_cmd(1))  # allowed, after them on the same sessions: they were dropped, not late
                own_pose.put(_pose(1))
                assert wait_heard(mine.cmd_vel, 1, DEADLINE_S) and wait_heard(mine.pose, 1, DEADLINE_S), heard
                with arrived:
                    assert [h for h in heard if h[0] not in (mine.cmd_vel, mine.pose)] == [], heard
        finally:
            for sub in subs:
                sub.undeclare()


def test_only_the_robot_side_may_put_scans_and_poses(acl_router):
    endpoint, creds = acl_router
    keys = Keys(ROBOT)
    with (
        _node("perception", keys, endpoint, creds / "perception.json5") as per,
        _node("planner", keys, endpoint, creds / "planner.json5") as pla,
        _node("bridge", keys, endpoint, creds / "bridge.json5") as bri,
    ):
        poses = per.queue(keys.pose, m.Pose, maxlen=100)
        fake = pla.publisher(keys.pose, msg_type=m.Pose)
        real = bri.publisher(keys.pose, msg_type=m.Pose)
        assert _retry_until(lambda: real.put(_pose(0)), poses, lambda p: p.step == 0) is not None
        fake.put(_pose(13))  # denied: the planner may not invent the robot's pose
        pla_goal_probe = per.queue(keys.mission_status, m.MissionStatus, maxlen=100)
        status_pub = pla.publisher(keys.mission_status, msg_type=m.MissionStatus)
        status = m.MissionStatus(stamp_s=0.0, step=5, state="running", monitored_ratio=0.0, detail="")
        assert _retry_until(lambda: status_pub.put(status), pla_goal_probe, lambda s: s.step == 5) is not None
        real.put(_pose(1))
        steps = _steps_until(poses, 1)
        assert 1 in steps and 13 not in steps


def test_a_service_cannot_fake_the_planners_liveliness_token(acl_router):
    endpoint, creds = acl_router
    keys = Keys(ROBOT)
    with _node("follower", keys, endpoint, creds / "follower.json5") as fol:
        watch = fol.watch_liveliness()
        with Node("perception", keys, ZenohConfig(mode="client", connect=(endpoint,),
                  config_file=str(creds / "perception.json5")), announce=False) as per:
            forged = per.session.liveliness().declare_token(keys.liveliness("planner"))  # denied
            per.announce()  # its own token, declared after the forged one on the same session
            assert watch.wait_for(lambda a: "perception" in a, DEADLINE_S)
            assert "planner" not in watch.alive()
            forged.undeclare()
        with _node("planner", keys, endpoint, creds / "planner.json5"):
            assert watch.wait_for(lambda a: "planner" in a, DEADLINE_S)  # the real planner's passes


def test_a_wrong_password_cannot_join(acl_router, tmp_path):
    endpoint, creds = acl_router
    keys = Keys(ROBOT)
    wrong = _credentials(tmp_path / "wrong.json5", "follower", "not-the-password")
    nobody = tmp_path / "nobody.json5"
    nobody.write_text("{}")
    # a client needs the router: the session does not open at all
    for bad in (wrong, nobody):
        with pytest.raises(ConfigError, match="cannot open the zenoh session"):
            _node("follower", keys, endpoint, bad).open()
    # a peer opens alone (it may have other peers) but the router never accepts it
    with (
        _node("simulator", keys, endpoint, creds / "simulator.json5") as sim,
        _node("follower", keys, endpoint, wrong, mode="peer") as intruder,
        _node("follower", keys, endpoint, creds / "follower.json5") as fol,
    ):
        cmds = sim.queue(keys.cmd_vel, m.CmdVel, maxlen=100)
        assert list(intruder.session.info.routers_zid()) == []
        intruder.publisher(keys.cmd_vel, msg_type=m.CmdVel).put(_cmd(99))
        fol_cmd = fol.publisher(keys.cmd_vel, msg_type=m.CmdVel)
        # repeated until the subscription has reached the router (a single put could precede it)
        assert _retry_until(lambda: fol_cmd.put(_cmd(3)), cmds, lambda c: c.step == 3) is not None
        intruder.publisher(keys.cmd_vel, msg_type=m.CmdVel).put(_cmd(99))
        fol_cmd.put(_cmd(4))
        steps = _steps_until(cmds, 4)
        assert 4 in steps and 99 not in steps
        assert list(intruder.session.info.routers_zid()) == []


def test_the_lockstep_stack_runs_a_mission_through_the_acl_router(acl_router, tmp_path):
    endpoint, creds = acl_router
    keys = Keys(ROBOT)
    out = tmp_path / "out"
    common = ["--robot", keys.robot, "--connect", endpoint, "--zenoh-mode", "client", "--no-rrd"]
    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    try:
        for name in ("perception", "planner", "follower", "simulator"):
            argv = [sys.executable, "-m", f"services.{name}", *common,
                    "--zenoh-config", str(creds / f"{name}.json5")]
            if name == "simulator":
                argv += ["--map", "small", "--seed", "1", "--max-time", "3", "--out", str(out)]
            logs[name] = (tmp_path / f"{name}.log").open("w")
            procs[name] = subprocess.Popen(argv, cwd=REPO_ROOT, stdout=logs[name], stderr=subprocess.STDOUT)
        code = procs["simulator"].wait(timeout=120)
        # the others end on their own once they see the simulator's end of mission (sim_status);
        # waited for with a deadline: a SIGTERM while one is already exiting (its signal handlers
        # restored) killed it with -15 on a loaded machine
        for name in ("perception", "planner", "follower"):
            procs[name].wait(timeout=60)
    finally:
        stop_processes(procs.values())
        for f in logs.values():
            f.close()
    text = {n: (tmp_path / f"{n}.log").read_text() for n in procs}
    assert code == 0, text["simulator"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 30 and summary["end_reason"] == "timeout", summary
    for name in ("perception", "planner", "follower"):
        assert procs[name].returncode == 0, text[name]


def _retry_until(put, queue, predicate, timeout_s: float = DEADLINE_S):
    """Put (again every 0.1 s, until routes are known) until ``queue`` yields a matching message."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        put()
        got = queue.wait_for(predicate, timeout_s=0.1)  # a condition wait with a deadline
        if got is not None:
            return got
    return None


def _steps_until(queue, step: int, timeout_s: float = DEADLINE_S) -> set[int]:
    """The steps of every message taken from ``queue`` until one of ``step`` (then what is waiting)."""
    seen: set[int] = set()
    while step not in seen:
        msg = queue.take(timeout_s=timeout_s)
        if msg is None:
            break
        seen.add(int(msg.step))
    return seen | {int(msg.step) for msg in queue.drain()}




def test_the_ros2dds_user_joins_gets_the_rviz_topics_and_may_not_forge_them(acl_router, tmp_path):
    """zenoh-bridge-ros2dds authenticates as ros2dds (make secrets makes it): it joins, receives
    what the mada bridge publishes for RViz, may not put on those keys itself; a wrong password
    for it cannot join."""
    endpoint, creds = acl_router
    keys = Keys(ROBOT)
    wrong = _credentials(tmp_path / "wrong-ros.json5", "ros2dds", "not-the-password")
    with pytest.raises(ConfigError, match="cannot open the zenoh session"):
        _node("ros2dds", keys, endpoint, wrong).open()
    with (
        _node("bridge", keys, endpoint, creds / "bridge.json5") as bridge,
        _node("ros2dds", keys, endpoint, creds / "ros2dds.json5", mode="client") as ros,
    ):
        assert list(ros.session.info.routers_zid())  # accepted by the router
        got: list[bytes] = []
        forged: list[bytes] = []
        sub = ros.session.declare_subscriber("bot1/mada_path", lambda smp: got.append(smp.payload.to_bytes()))
        mine = bridge.session.declare_subscriber("bot1/mada_goal",
                                                 lambda smp: forged.append(smp.payload.to_bytes()))
        put = bridge.session.declare_publisher("bot1/mada_path")
        deadline = time.monotonic() + DEADLINE_S
        while not got and time.monotonic() < deadline:  # until the subscription reached the router
            put.put(b"path")
            bridge.closing.wait(0.05)
        assert got and got[0] == b"path"
        ros.session.put("bot1/mada_goal", b"forged")  # denied: only the bridge publishes these
        bridge.session.put("bot1/mada_goal", b"real")  # allowed, after it on the same router
        deadline = time.monotonic() + DEADLINE_S
        while b"real" not in forged and time.monotonic() < deadline:
            bridge.closing.wait(0.05)
        assert forged == [b"real"]
        sub.undeclare()
        mine.undeclare()
        put.undeclare()


def test_mada_up_realtime_ignores_a_local_client_without_credentials(tmp_path):
    """`mada up --realtime`: its router authenticates every session and applies the robot's ACL.
    A local process without credentials, as a client or as a peer, floods cmd_vel with "turn on
    the spot at full rate" for the whole mission: the robot does not obey (it drives its own
    paths). The per-run credentials are in a private folder (0700, files 0600), removed at the end."""
    robot = f"rt-acl-{os.getpid()}"
    keys = Keys(robot)
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    log = tmp_path / "up.log"
    argv = [sys.executable, "-m", "services.commands.cli", "up", "--realtime", "--map", "small",
            "--seed", "1", "--max-time", "12", "--robot", robot, "--no-rrd", "--out", str(out)]
    attackers: list[Node] = []
    refused: list[str] = []
    with log.open("w") as f:
        up = subprocess.Popen(argv, cwd=REPO_ROOT, stdout=f, stderr=subprocess.STDOUT,
                              env=dict(os.environ, TMPDIR=str(tmp)))
    try:
        endpoint = _wait_endpoint(up, log)
        private = {str(p.relative_to(tmp)): p.stat().st_mode & 0o777 for p in tmp.rglob("*")}
        for mode in ("client", "peer"):
            node = Node(f"intruder-{mode}", keys, ZenohConfig(mode=mode, connect=(endpoint,)), announce=False)
            try:
                node.open()
            except ConfigError:
                refused.append(mode)
                continue
            attackers.append(node)
        spin = [a.publisher(keys.cmd_vel, msg_type=m.CmdVel) for a in attackers]
        step, rate = 0, threading.Event()
        while up.poll() is None:  # until the mission is over
            step += 1
            for pub in spin:
                pub.put(m.CmdVel(stamp_s=0.1 * step, step=step, v_mps=0.0, w_rps=1.5))
            rate.wait(0.005)  # the attack's rate (200 Hz, above the follower's 10 Hz), not a synchronisation
        up.wait(timeout=120)
    finally:
        for a in attackers:
            a.close()
        if up.poll() is None:
            up.kill()
            up.wait()
    text = log.read_text()
    assert up.returncode == 0, text
    summary = json.loads((out / "summary.json").read_text())
    traj = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    turned = float(np.sum(np.diff(np.unwrap(traj[:, 3]))))  # left turn in total, rad
    # obeyed, the robot turns on the spot (1.5 rad/s, 12 s): it drove its own paths instead
    assert summary["path_length_m"] > 0.5 and turned < 2 * np.pi, (summary, turned)
    assert refused[:1] == ["client"], refused  # a client without a password cannot even open
    folders = [name for name in private if "/" not in name]
    assert len(folders) == 1 and private[folders[0]] == 0o700, private  # the per-run credentials
    assert {mode for name, mode in private.items() if "/" in name} == {0o600}, private
    assert list(tmp.iterdir()) == []  # removed at the end


def _wait_endpoint(up: subprocess.Popen, log: Path, timeout_s: float = 60.0) -> str:
    """The router endpoint `mada up` prints ("mada up: mission <id> on tcp/127.0.0.1:<port>; ...")."""
    deadline = time.monotonic() + timeout_s
    pattern = re.compile(r" on (tcp/127\.0\.0\.1:\d+)")
    wait = threading.Event()
    while time.monotonic() < deadline and up.poll() is None:
        found = pattern.search(log.read_text())
        if found:
            return found.group(1)
        wait.wait(0.05)  # polling the log file, up to the deadline
    raise AssertionError(f"mada up printed no endpoint: {log.read_text()}")
