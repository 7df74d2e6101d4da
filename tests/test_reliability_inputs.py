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
from services.commands.launcher import stop_processes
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
                 "--no-rrd", "--realtime", "--wait-for", "", "--max-time", "60",
                 "--out", str(tmp_path / "o")],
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


def _mada(*args, timeout_s=120.0):
    return subprocess.run([sys.executable, "-m", "services.commands.cli", *map(str, args)], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=timeout_s,
                          env=dict(os.environ, MPLBACKEND="Agg"))


def _bad_resolution_map(tmp_path: Path) -> Path:
    (tmp_path / "m.pgm").write_bytes(b"P5\n10 10\n255\n" + bytes([254]) * 100)
    yaml = tmp_path / "m.yaml"
    yaml.write_text("image: m.pgm\nresolution: 1e300\norigin: [0, 0, 0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return yaml


def test_bad_maps_outputs_and_people_counts_are_one_line_before_the_mission(tmp_path):
    """Rows 9, 11, 12, 13: an OverflowError traceback, a silent hang, a traceback after the whole
    mission, exit 1 after 19 s: now one line and exit 2, before anything runs."""
    a_file = tmp_path / "file"
    a_file.write_text("x")
    t0 = time.monotonic()
    _one_error_line(_mada("mission", "--map", _bad_resolution_map(tmp_path), "--out", tmp_path / "o"),
                    "resolution must lie in")
    _one_error_line(_mada("mission", "--obstacles", "100000", "--out", tmp_path / "o", "--no-rrd"),
                    "do not fit")
    _one_error_line(_mada("mission", "--out", a_file / "sub", "--no-rrd"), "output folder", "not writable")
    _one_error_line(_mada("up", "--map", tmp_path / "missing.yaml", "--out", tmp_path / "u"),
                    "does not exist")
    _one_error_line(_mada("up", "--map", _bad_resolution_map(tmp_path), "--out", tmp_path / "u"),
                    "resolution must lie in")
    _one_error_line(_mada("up", "--recordings", a_file / "rec", "--out", tmp_path / "u"), "recordings folder")
    _one_error_line(_mada("up", "--obstacles", "2000", "--out", tmp_path / "u"), "do not fit")
    assert time.monotonic() - t0 < 60  # seven refusals, none of them after a mission


def test_a_second_mada_up_on_a_live_out_folder_is_refused(tmp_path):
    """Row 8: the first mission printed the second one's summary."""
    from services.runtime.output_files import OutLock

    out = tmp_path / "out"
    with OutLock(out):  # a live mission holds the folder
        _one_error_line(_mada("up", "--out", out, "--no-rrd", "--max-time", "1"),
                        "used by another live mission")
    with OutLock(out):  # released when the holder ends (also when it dies: the kernel drops flock)
        pass


def test_a_failed_output_write_leaves_no_summary_beside_a_partial_trajectory(tmp_path, monkeypatch):
    """Row 12: on a full disk a valid-looking summary.json sat beside a 0-byte trajectory.csv."""
    import errno

    from common.errors import UserInputError
    from common.mission.config import MissionConfig
    from common.mission.runner import run_mission
    from services.commands import mission_cmd
    from services.runtime import output_files

    result = run_mission(MissionConfig(map="small", seed=1, max_time_s=1.0))
    real = output_files.os.fsync

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(output_files.os, "fsync", full_disk)
    with pytest.raises(UserInputError, match="No space left on device"):
        mission_cmd.write_outputs(result, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing partial, no summary
    monkeypatch.setattr(output_files.os, "fsync", real)
    mission_cmd.write_outputs(result, tmp_path)
    assert {"summary.json", "trajectory.csv", "summary.png"} <= {p.name for p in tmp_path.iterdir()}
