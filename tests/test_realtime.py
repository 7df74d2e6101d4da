"""Real-time mode (hardware): every service works on the newest data at its own rate.

The whole stack runs a mission at wall-clock speed, and the follower's watchdog stops the robot
when the planner dies.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

from common import messages as m
from common.keys import Keys
from services.commands.launcher import stop_processes
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint

DEADLINE_S = 60.0


def test_mada_up_in_real_time_makes_progress(tmp_path):
    out = tmp_path / "rt"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.commands.cli",
            "up",
            "--map",
            "small",
            "--seed",
            "1",
            "--max-time",
            "12",
            "--realtime",
            "--no-rrd",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == "timeout"
    assert summary["path_length_m"] > 0.5  # the robot followed paths planned in real time
    assert summary["planning_ms"]["count"] >= 3  # each replanning status reached the simulator
    assert summary["monitored_ratio"] > 0.03  # the start room alone is ~4 % of `small`: it saw more
    assert not summary["collided"]


def test_the_robot_stops_within_half_a_second_when_the_planner_dies(tmp_path):
    keys = Keys("t-watchdog")
    endpoint = loopback_endpoint(free_tcp_port())
    common = ["--robot", keys.robot, "--connect", endpoint, "--no-rrd", "--realtime"]
    procs = {}
    with Node("watchdog-test", keys, ZenohConfig(mode="router", listen=(endpoint,))) as node:
        cmds = node.queue(keys.cmd_vel, m.CmdVel, maxlen=10_000)
        watch = node.watch_liveliness()
        try:
            for name in ("perception", "planner", "follower"):
                procs[name] = subprocess.Popen(
                    [sys.executable, "-m", f"services.{name}", *common],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                )
            procs["simulator"] = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "services.simulator",
                    *common,
                    "--map",
                    "small",
                    "--seed",
                    "2",
                    "--max-time",
                    "120",
                    "--out",
                    str(tmp_path / "out"),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
            )
            moving = cmds.wait_for(lambda c: c.v_mps > 0.05, timeout_s=DEADLINE_S)
            assert moving is not None, "the robot never drove"
            procs["planner"].send_signal(signal.SIGKILL)
            killed_at = time.monotonic()
            stopped = cmds.wait_for(lambda c: c.v_mps == 0.0 and c.w_rps == 0.0, timeout_s=2.0)
            latency = time.monotonic() - killed_at
            assert stopped is not None, "no zero command after the planner died"
            assert latency <= 0.5, f"zero velocity came {latency:.3f} s after the planner died"
            later = [cmds.wait_for(lambda c: True, timeout_s=2.0) for _ in range(5)]
            assert all(c is not None and c.v_mps == 0.0 for c in later), "the robot must stay stopped"
            assert watch.wait_for(lambda alive: "planner" not in alive, timeout_s=5.0)
        finally:
            stop_processes(procs.values(), grace_s=15.0)
