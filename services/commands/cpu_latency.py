"""Keep the CPUs out of deep idle states while a lockstep mission runs (Linux PM QoS).

In lockstep the stages of one step run one after the other in different processes, so each
process sleeps most of every step and its CPU goes idle in between. Waking from idle is slow: on
the development VM (cpuidle driver ``haltpoll``, ``guest_halt_poll_ns=0``) the same 14 kB
``DynamicAreas`` decode takes 51 us in a hot loop and 245 us right after a 5 ms sleep, and every
stage of a distributed step pays that (the in-process runner never sleeps). Writing a latency
bound to ``/dev/cpu_dma_latency``, the kernel's PM QoS interface (what ``cyclictest`` and tuned's
``latency-performance`` profile do), keeps every CPU in idle states with an exit latency under
the bound (0 us: polling) for as long as the file stays open; the kernel drops the request when
the file is closed, which includes any exit of the process, a SIGKILL too.

The cost is power: an idle CPU polls instead of halting. ``mada up`` holds the request in lockstep
mode by default (``--cpu-latency-us``), where the mission's speed is the point; a real robot
decides for itself (``docs/hardware.md``). Writing the device needs root (or a udev rule); without
it the stack runs the same, only slower, and says so in one line.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

DEVICE = Path("/dev/cpu_dma_latency")
ENV = "MADA_CPU_LATENCY_US"


def parse_latency(text: str) -> int | None:
    """``--cpu-latency-us`` / ``MADA_CPU_LATENCY_US``: microseconds >= 0, or ``off`` (None)."""
    value = text.strip().lower()
    if value in ("off", "none", ""):
        return None
    try:
        us = int(value)
    except ValueError:
        raise ValueError(f"must be a whole number of microseconds or 'off', got {text!r}") from None
    if not 0 <= us <= 2_000_000_000:
        raise ValueError(f"must be between 0 and 2000000000 microseconds, got {us}")
    return us


class CpuLatencyHold:
    """``with CpuLatencyHold(0) as hold:``; ``hold.held`` says whether the request is in force."""

    def __init__(self, max_us: int | None, *, device: Path = DEVICE) -> None:
        self.max_us = max_us
        self.device = Path(device)
        self.held = False
        self.error: str | None = None  # why the request could not be made
        self._fd: int | None = None

    def __enter__(self) -> CpuLatencyHold:
        if self.max_us is None:
            return self
        try:
            fd = os.open(self.device, os.O_WRONLY)
        except OSError as exc:
            self.error = f"cannot open {self.device}: {exc.strerror or exc}"
            return self
        try:
            os.write(fd, struct.pack("=i", self.max_us))
        except OSError as exc:
            os.close(fd)
            self.error = f"cannot write {self.device}: {exc.strerror or exc}"
            return self
        self._fd, self.held = fd, True
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # the kernel drops the request with the last open file
            self._fd, self.held = None, False
