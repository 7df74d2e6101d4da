"""`mada up` reports a service that dies, by name, and stops the mission."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from process_tools import pid_of  # tests/ is on sys.path (pytest prepend mode)

from common.keys import Keys
from services.runtime import Node, ZenohConfig


def test_mada_up_reports_a_killed_service_by_name(tmp_path):
    robot = f"t-up-{os.getpid()}"
    up = subprocess.Popen(
        [sys.executable, "-m", "services.commands.cli", "up", "--map", "small", "--seed", "0",
         "--max-time", "300", "--robot", robot, "--no-rrd", "--out", str(tmp_path / "up")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        # watch the stack's liveliness through a peer of the launcher's router: find its endpoint
        line = up.stdout.readline()  # "mada up: mission <id> on tcp/127.0.0.1:<port>; ..."
        endpoint = line.split(" on ")[1].split(";")[0]
        with Node("up-test", Keys(robot), ZenohConfig(connect=(endpoint,))) as node:
            watch = node.watch_liveliness()
            assert watch.wait_for(lambda alive: {"planner", "follower", "simulator"} <= alive, timeout_s=60)
            pid = pid_of("services.follower", robot)
            assert pid is not None
            os.kill(pid, signal.SIGKILL)
            _, err = up.communicate(timeout=60)
    finally:
        if up.poll() is None:
            up.kill()
            up.communicate()
    assert up.returncode != 0
    assert "follower died" in err or "follower lost its liveliness token" in err
    assert "services that died: follower" in err
