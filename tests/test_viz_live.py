"""A live view the way compose sets it up: ``MADA_VIEWER`` in the services' environment.

`mada up` starts the four services with the caller's environment; with ``MADA_VIEWER`` set (and no
``--connect``) each service picks the URL up itself, as the compose services do
(docker-compose.yml). The viewer here is rerun's own gRPC server, headless, saving what it receives
(`rerun --serve-grpc --save`): every service's entities must arrive there, under one recording id,
and no .rrd file is written beside. Docker itself cannot run on this machine; the compose file's
part (the variable reaches every service, host.docker.internal is the host) is in test_compose.py.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
from conftest import REPO_ROOT, mada_command
from rerun.chunk import RrdReader

RERUN = Path(sys.executable).with_name("rerun")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _entities(path: Path) -> tuple[set[str], set[str]]:
    """Entity paths and recording ids of an .rrd (empty while nothing complete is there)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a streamed file has no footer: read by a whole scan
            reader = RrdReader(str(path))
            entities = {str(chunk.entity_path) for chunk in reader.stream().to_chunks()}
            ids = {str(s.recording_id) for s in reader.recordings() if s.kind == "recording"}
    except Exception:  # not there yet, or a chunk still being written
        return set(), set()
    return entities, ids


# one entity each service alone logs (services/*/service.py via services/viz/rerun_log.py)
FROM = {
    "simulator": "/world/robot",
    "perception": "/world/dynamic_areas/dense",
    "planner": "/world/planner/path",
    "follower": "/metrics/cmd/v_mps",
}


def test_mada_viewer_in_the_environment_streams_every_service_to_a_viewer(tmp_path: Path) -> None:
    if not RERUN.is_file():
        pytest.skip(f"no rerun command next to {sys.executable}")
    port = _free_port()
    received = tmp_path / "received.rrd"
    viewer = subprocess.Popen([str(RERUN), "--serve-grpc", "--port", str(port), "--save", str(received)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not _listening(port):
            assert viewer.poll() is None and time.monotonic() < deadline, "no rerun gRPC server"
            time.sleep(0.1)  # the polling interval of a condition with a deadline
        env = dict(os.environ, MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1",
                   MADA_VIEWER=f"rerun+http://127.0.0.1:{port}/proxy")
        up = subprocess.run(
            [*mada_command(), "up", "--max-time", "6", "--seed", "1", "--quiet",
             "--out", str(tmp_path / "out"), "--recordings", str(tmp_path / "recordings")],
            cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=300,
        )
        assert up.returncode == 0, up.stderr[-2000:]
        deadline = time.monotonic() + 60
        entities: set[str] = set()
        ids: set[str] = set()
        while not set(FROM.values()) <= entities:
            assert time.monotonic() < deadline, f"missing {sorted(set(FROM.values()) - entities)}"
            time.sleep(0.2)  # the polling interval of a condition with a deadline
            entities, ids = _entities(received)
    finally:
        if viewer.poll() is None:
            os.killpg(viewer.pid, signal.SIGTERM)
        viewer.wait(timeout=30)
    mission_id = json.loads((tmp_path / "out" / "summary.json").read_text())["mission_id"]
    assert ids == {mission_id}  # the four processes in one recording, the mission's
    assert not list((tmp_path / "recordings").rglob("*.rrd"))  # streamed instead of written
