"""The PM QoS hold `mada up` keeps during a lockstep mission (services/commands/cpu_latency.py)."""

from __future__ import annotations

import argparse
import struct
import subprocess
import sys

import pytest

from common.errors import UserInputError
from services.commands.cpu_latency import CpuLatencyHold, parse_latency
from services.commands.launcher import cpu_latency_setting


def test_parse_latency():
    assert parse_latency("0") == 0
    assert parse_latency(" 50 ") == 50
    assert parse_latency("off") is None and parse_latency("OFF") is None
    for bad in ("-1", "1.5", "fast", "3000000000"):
        with pytest.raises(ValueError):
            parse_latency(bad)


def test_the_request_is_written_and_released(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuLatencyHold(0, device=device) as hold:
        assert hold.held and hold.error is None
        assert device.read_bytes() == struct.pack("=i", 0)  # the kernel reads one native int32
    assert not hold.held
    with CpuLatencyHold(None, device=device) as hold:  # off: nothing opened
        assert not hold.held and hold.error is None


def test_a_device_that_cannot_be_used_is_an_error_not_a_crash(tmp_path):
    with CpuLatencyHold(0, device=tmp_path / "missing") as hold:
        assert not hold.held
        assert "cannot open" in hold.error and "missing" in hold.error


def test_the_default_is_zero_in_lockstep_and_off_in_real_time(monkeypatch):
    monkeypatch.delenv("MADA_CPU_LATENCY_US", raising=False)
    ns = argparse.Namespace
    assert cpu_latency_setting(ns(cpu_latency_us=None, realtime=False)) == 0
    assert cpu_latency_setting(ns(cpu_latency_us=None, realtime=True)) is None
    assert cpu_latency_setting(ns(cpu_latency_us="off", realtime=False)) is None
    assert cpu_latency_setting(ns(cpu_latency_us=20, realtime=True)) == 20
    monkeypatch.setenv("MADA_CPU_LATENCY_US", "off")
    assert cpu_latency_setting(ns(cpu_latency_us=None, realtime=False)) is None
    monkeypatch.setenv("MADA_CPU_LATENCY_US", "soon")
    with pytest.raises(UserInputError, match="MADA_CPU_LATENCY_US must be a whole number"):
        cpu_latency_setting(ns(cpu_latency_us=None, realtime=False))


def test_a_bad_option_is_one_error_line():
    proc = subprocess.run([sys.executable, "-m", "services.commands.cli", "up", "--cpu-latency-us", "soon"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert len(lines) == 1 and "--cpu-latency-us" in lines[0] and "Traceback" not in proc.stderr
