"""Output files that are whole or absent, and output folders checked before a mission runs.

- ``write_atomic(path, data)``: a temporary file beside ``path``, written, fsynced, renamed over
  ``path``, then the folder fsynced: a reader (or a crash, a full disk) sees the old file or the
  new one, never a part. Failures are one ``UserInputError`` line naming the file.
- ``check_writable(folder, what)``: create the folder and a probe file in it before any work, so a
  read-only or impossible ``--out`` fails at once instead of after the whole mission.
- ``write_summary(summary, out)``, ``write_trajectory(array, path)``: a mission's summary.json and
  trajectory.csv (``mada mission``, the simulator and the bridge write them alike);
- ``OutLock``: an exclusive ``flock`` on ``<out>/.mada.lock`` held while a mission writes there; a
  second live mission on the same ``--out`` is refused (the kernel drops the lock when the holder
  dies, however it dies, so a stale lock never blocks).

Missions write ``summary.json`` last (``trajectory.csv`` and the figures first): a ``summary.json``
means the whole output is there (issue 18: a full disk left a valid-looking summary beside a
0-byte trajectory).
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import tempfile
from pathlib import Path

from common.errors import UserInputError

LOCK_NAME = ".mada.lock"


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` as a whole (temp file, fsync, rename, fsync of the folder)."""
    path = Path(path)
    raw = data.encode() if isinstance(data, str) else bytes(data)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError as exc:
        raise UserInputError(f"cannot write {path}: {_why(exc)}") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def save_figure_atomic(fig, path: Path, **kw) -> None:
    """``fig.savefig`` into memory (format from the suffix), then ``write_atomic``."""
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", **kw)
    write_atomic(path, buf.getvalue())


def write_summary(summary: dict, out: Path) -> None:
    """summary.json, last of a mission's outputs: once it is there, the rest is too."""
    write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")


def write_trajectory(trajectory, path: Path) -> None:
    """The robot's trajectory (an array), one row per control step: t_s, x_m, y_m, yaw_rad (full
    precision)."""
    import numpy as np

    buf = io.BytesIO()
    np.savetxt(buf, trajectory, delimiter=",", header="t_s,x_m,y_m,yaw_rad", comments="", fmt="%.17g")
    write_atomic(path, buf.getvalue())


def check_writable(folder: Path, what: str) -> None:
    """Create ``folder`` and write (and remove) a probe file in it; one error line if that fails."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".mada-probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserInputError(f"the {what} '{folder}' is not writable: {_why(exc)}") from None


class OutLock:
    """``with OutLock(out):`` -- this process is the only live mission writing to ``out``."""

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / LOCK_NAME
        self._fd: int | None = None

    def __enter__(self) -> OutLock:
        check_writable(self.path.parent, "output folder")
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise UserInputError(f"cannot create {self.path}: {_why(exc)}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise UserInputError(
                f"--out {self.path.parent} is used by another live mission (pid {holder}); "
                "choose another --out or wait for it to end"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)  # closing drops the lock; the file stays (harmless, reused)
            self._fd = None
