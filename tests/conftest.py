"""Shared fixtures: the repository root, the real ROS maps and a runner for the `mada` command."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_maps_dir() -> Path | None:
    """The folder of real ROS maps: ../shared/maps beside the checkout (CI), else /work/shared/maps."""
    for candidate in (REPO_ROOT.parent / "shared" / "maps", Path("/work/shared/maps")):
        if candidate.is_dir():
            return candidate
    return None


def mada_command() -> list[str]:
    """The installed console script next to this interpreter, else `python -m services.commands.cli`."""
    script = Path(sys.executable).with_name("mada")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    found = shutil.which("mada")
    return [found] if found else [sys.executable, "-m", "services.commands.cli"]


@pytest.fixture(scope="session")
def ros_maps_dir() -> Path:
    found = shared_maps_dir()
    if found is None:
        pytest.skip("no shared ROS maps folder (../shared/maps or /work/shared/maps)")
    return found


@pytest.fixture(scope="session")
def run_mada() -> Callable[..., subprocess.CompletedProcess[str]]:
    """Run `mada ARGS...` as a real process (cwd = repo root, headless matplotlib), with a timeout."""

    def run(args: Sequence[str | Path], *, timeout_s: float = 180.0, cwd: Path | None = None):
        env = dict(os.environ, MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")
        return subprocess.run(
            [*mada_command(), *map(str, args)],
            cwd=cwd or REPO_ROOT, env=env, capture_output=True, text=True, timeout=timeout_s, check=False,
        )

    return run


@pytest.fixture(scope="session", autouse=True)
def state_key_outside_home(tmp_path_factory):
    """Snapshots are signed with a key kept outside the state folder (services/runtime/checkpoint.py); the
    tests (and the services they start, which inherit the environment) use one of their own
    instead of creating ~/.config/mada/state.key."""
    key = tmp_path_factory.mktemp("state-key") / "state.key"
    old = os.environ.get("MADA_STATE_KEY_FILE")
    os.environ["MADA_STATE_KEY_FILE"] = str(key)
    yield key
    if old is None:
        os.environ.pop("MADA_STATE_KEY_FILE", None)
    else:
        os.environ["MADA_STATE_KEY_FILE"] = old
