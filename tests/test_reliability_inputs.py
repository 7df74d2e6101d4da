"""Careless arguments and faults of the run (issue 18, rows 7, 8, 12, 13, 15).

Bad arguments and files are found before a mission runs: one line, exit 2, no traceback. A
real-time simulator that was stopped (SIGSTOP) does not catch up by running the missed steps.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common import messages as m
from common.keys import Keys
from services.launcher import stop_processes
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint

REPO_ROOT = Path(__file__).resolve().parents[1]
DEADLINE_S = 60.0


def _one_error_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(("service", "option", "value"), [
    ("follower", "--pose-timeout", "nan"),
    ("follower", "--path-timeout", "nan"),
    ("follower", "--pose-timeout", "0"),
    ("simulator", "--cmd-timeout", "nan"),
    ("simulator", "--resend", "0"),
    ("simulator", "--step-timeout", "-1"),
    ("perception", "--startup-timeout", "inf"),
])
def test_nan_and_non_positive_timeouts_are_refused(service, option, value):
    """Row 15: a NaN watchdog never fired, --resend 0 made a busy loop."""
    proc = subprocess.run([sys.executable, "-m", f"services.{service}", option, value],
                          cwd=REPO_ROOT, capture_output=True, text=True, timeout=DEADLINE_S)
    _one_error_line(proc, option, "> 0")


def test_a_stopped_real_time_simulator_does_not_run_the_missed_steps(tmp_path):
    """Row 7: SIGSTOP then SIGCONT used to run every missed step back to back."""
    keys = Keys(f"t-sigstop-{os.getpid()}")
    endpoint = loopback_endpoint(free_tcp_port())
    err = tmp_path / "simulator.stderr"
    with Node("observer", keys, ZenohConfig(mode="router", listen=(endpoint,))) as node:
        clocks = node.queue(keys.clock, m.Clock, maxlen=10_000)
        with open(err, "w") as f:
            sim = subprocess.Popen(
                [sys.executable, "-m", "services.simulator", "--robot", keys.robot, "--connect", endpoint,
                 "--no-rrd", "--realtime", "--wait-for", "", "--max-time", "60", "--out", str(tmp_path / "o")],
                cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=f)
        try:
            assert clocks.wait_for(lambda c: c.step >= 5, timeout_s=DEADLINE_S) is not None
            sim.send_signal(signal.SIGSTOP)
            stopped_s = 1.5
            time.sleep(stopped_s)  # the fault itself: the process is stopped this long
            clocks.drain()
            sim.send_signal(signal.SIGCONT)
            t0 = time.monotonic()
            window_s = 0.5
            burst = []
            while (rem := t0 + window_s - time.monotonic()) > 0:
                c = clocks.take(timeout_s=rem)
                if c is not None:
                    burst.append(c.step)
        finally:
            sim.send_signal(signal.SIGCONT)
            stop_processes([sim], grace_s=10.0)
    # at 10 steps a second, half a second holds ~5 steps; catching up would add the ~15 missed ones
    assert len(burst) <= window_s / 0.1 + 3, f"{len(burst)} steps within {window_s} s after SIGCONT: {burst}"
    assert "fell behind the wall clock" in err.read_text()
