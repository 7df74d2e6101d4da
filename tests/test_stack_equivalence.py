"""The whole distributed stack end to end (`mada up`), against the in-process runner.

`mada up --seed 3` and `mada mission --seed 3` must give the same summary and the same
trajectory bit for bit, and the per-service recordings must load back as one recording.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from common.mission.summary import comparable

ARGS = ["--map", "small", "--seed", "3", "--max-time", "30"]
SERVICE_ENTITIES = {
    "simulator": {"/world/robot", "/world/people/truth", "/world/map"},
    "perception": {"/world/people/seen", "/world/dynamic_areas/dense"},
    "planner": {"/world/planner/path", "/world/partitions", "/metrics/monitored_ratio"},
    "follower": {"/metrics/cmd/v_mps"},
}


def _mada(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "services.commands.cli", *argv], capture_output=True, text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("stack")
    up = _mada("up", *ARGS, "--out", str(root / "up"), "--recordings", str(root / "rec"))
    assert up.returncode == 0, up.stderr
    mission = _mada("mission", *ARGS, "--out", str(root / "mission"), "--no-rrd")
    assert mission.returncode == 0, mission.stderr
    return {"up": root / "up", "mission": root / "mission", "rec": root / "rec"}


def test_distributed_and_in_process_runs_agree(runs):
    a = json.loads((runs["up"] / "summary.json").read_text())
    b = json.loads((runs["mission"] / "summary.json").read_text())
    assert comparable(a) == comparable(b)
    # the same replans (their times differ): the simulator takes them from the planner's status
    assert a["planning_ms"]["count"] == b["planning_ms"]["count"] > 5
    assert a["steps"] == 300 and a["path_length_m"] > 1.0  # the robot really moved
    ta = np.loadtxt(runs["up"] / "trajectory.csv", delimiter=",", skiprows=1)
    tb = np.loadtxt(runs["mission"] / "trajectory.csv", delimiter=",", skiprows=1)
    assert ta.shape == tb.shape == (301, 4)
    assert np.array_equal(ta, tb)


def test_each_service_recording_loads_into_one_recording(runs):
    folders = [p for p in runs["rec"].iterdir() if p.is_dir()]
    assert len(folders) == 1, folders  # recordings/<mission_id>/
    files = {p.stem: p for p in folders[0].glob("*.rrd")}
    assert set(files) == set(SERVICE_ENTITIES)
    recording_ids = set()
    for service, path in files.items():
        reader = RrdReader(str(path))
        chunks = reader.stream().to_chunks()
        entities = {str(ch.entity_path) for ch in chunks}
        missing = SERVICE_ENTITIES[service] - entities
        assert not missing, f"{service}.rrd lacks {missing}"
        recording_ids |= {entry.recording_id for entry in reader.recordings()}
    assert len(recording_ids) == 1  # one recording id: the viewer merges the files on load


# the robot starts in a people region: within 30 s a person walks at it and the safety layer steers
# half the people react to the robot (with all of them attentive, since the cosine follower, the
# people of this 30 s stretch keep out of its way and the layer has nothing to do)
LAYER_ARGS = ["--map", "small", "--seed", "0", "--max-time", "30", "--start", "23.5,5.4,0",
              "--crowd", "reactive", "--attentiveness", "0.5", "--safety-layer", "on"]


def test_distributed_and_in_process_runs_agree_with_the_safety_layer_and_the_reactive_crowd(tmp_path):
    """The follower joins the tracked people (obstacles) of each step: the lockstep stays exact."""
    up = _mada("up", *LAYER_ARGS, "--out", str(tmp_path / "up"), "--no-rrd")
    assert up.returncode == 0, up.stderr
    mission = _mada("mission", *LAYER_ARGS, "--out", str(tmp_path / "mission"), "--no-rrd")
    assert mission.returncode == 0, mission.stderr
    off = _mada("mission", *LAYER_ARGS[:-1], "off", "--out", str(tmp_path / "off"), "--no-rrd")
    assert off.returncode == 0, off.stderr
    a = json.loads((tmp_path / "up" / "summary.json").read_text())
    b = json.loads((tmp_path / "mission" / "summary.json").read_text())
    assert comparable(a) == comparable(b)
    assert a["safety_layer"] is True and a["crowd"] == "reactive" and a["attentiveness"] == 0.5
    ta, tb, t_off = (np.loadtxt(tmp_path / d / "trajectory.csv", delimiter=",", skiprows=1)
                     for d in ("up", "mission", "off"))
    assert np.array_equal(ta, tb)
    assert ta.shape != t_off.shape or not np.array_equal(ta, t_off)  # the layer did steer
