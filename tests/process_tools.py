"""Finding the service processes a test started (for SIGKILL fault injection)."""

from __future__ import annotations

from pathlib import Path


def pid_of(module: str, robot: str) -> int | None:
    """The pid of the running process whose command line names ``module`` and ``robot``, if any."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if module.encode() in cmd and robot.encode() in cmd:
            return int(entry.name)
    return None
