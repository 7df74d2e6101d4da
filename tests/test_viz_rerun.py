"""Rerun recordings as a user opens them: read back from the .rrd file (`rerun.chunk.RrdReader`).

The world is in metres with frames (the robot's Transform3D, the laser as its child, the map image
placed by a transform), classes come from an AnnotationContext, events are TextLogs with levels, the
mission's parameters are recording properties, and the blueprint covers every scalar series.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from common import messages as m
from common.mission.config import MissionConfig
from common.mission.runner import run_mission
from services.viz import rerun_log
from services.viz.mission_observer import RerunMissionObserver


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("rrd") / "mission.rrd"
    result = run_mission(MissionConfig(max_time_s=12.0, seed=1), observers=(RerunMissionObserver(path),))
    return path, result.summary


def _columns(path: Path) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for c in RrdReader(str(path)).stream().to_chunks():
        out.setdefault(str(c.entity_path), set()).update(c.to_record_batch().schema.names)
    return out


def _column(path: Path, entity: str, column: str) -> list:
    values = []
    for c in RrdReader(str(path)).stream().to_chunks():
        if str(c.entity_path) == entity:
            batch = c.to_record_batch()
            if column in batch.schema.names:
                values += batch.column(column).to_pylist()
    return values


def test_frames_are_transforms_in_metres(recording):
    path, summary = recording
    cols = _columns(path)
    assert "Transform3D:translation" in cols["/world/robot"]
    assert "Transform3D:rotation_axis_angle" in cols["/world/robot"]
    assert "Transform3D:translation" in cols["/world/robot/laser"]  # the mount: robot -> laser
    assert "Points2D:positions" in cols["/world/robot/laser/scan"]  # the returns in the laser frame
    assert {"Transform3D:scale", "Image:buffer"} <= cols["/world/map"]  # the image placed in metres
    rows = _column(path, "/world/robot", "Transform3D:translation")
    assert len(rows) == summary["steps"]
    traj = np.array([r[0][:2] for r in rows])
    scale = _column(path, "/world/map", "Transform3D:scale")[0][0]
    assert scale[0] == pytest.approx(0.05)  # metres per pixel of `small`
    # in metres: the robot moves no faster than v_max = 0.5 m/s between steps of 0.1 s
    assert np.all(np.hypot(*np.diff(traj, axis=0).T) <= 0.05 + 1e-6)
    first_scan = _column(path, "/world/robot/laser/scan", "Points2D:positions")[0]
    scan = np.vstack([np.asarray(p) for p in first_scan])
    assert 0.0 < np.hypot(scan[:, 0], scan[:, 1]).max() <= 30.0  # ranges in metres from the laser


def test_classes_events_and_properties(recording):
    path, summary = recording
    cols = _columns(path)
    assert "AnnotationContext:context" in cols["/world"]
    assert "AnnotationContext:context" in cols["/world/partitions"]
    assert "LineStrips2D:class_ids" in cols["/world/dynamic_areas/dense"]
    assert "LineStrips2D:draw_order" in cols["/world/planner/path"]
    texts = _column(path, "/events", "TextLog:text")
    levels = _column(path, "/events", "TextLog:level")
    assert any(t[0].startswith("goal chosen") for t in texts), texts
    assert texts[-1][0].startswith(f"end: {summary['end_reason']}")
    assert {lv[0] for lv in levels} <= {"INFO", "WARN", "ERROR", "DEBUG"}
    mission = cols["/__properties/mission"]
    assert {"map", "strategy", "follower", "seed", "o_th", "mission_id"} <= mission
    assert _column(path, "/__properties/mission", "strategy") == [["mada"]]
    name = _column(path, "/__properties", "RecordingInfo:name")
    assert name and "small" in name[0][0] and "seed 1" in name[0][0]


def test_observed_layer_is_a_one_byte_class_image(recording):
    path, _ = recording
    cols = _columns(path)
    assert "SegmentationImage:buffer" in cols["/world/observed"]
    assert not any(c.startswith("Image:") for c in cols["/world/observed"])  # no RGBA image per step
    fmt = _column(path, "/world/observed", "SegmentationImage:format")[0][0]
    buf = _column(path, "/world/observed", "SegmentationImage:buffer")[0][0]
    assert len(buf) == fmt["width"] * fmt["height"]  # one byte a cell
    assert set(np.unique(np.asarray(buf, dtype=np.uint8))) <= {0, rerun_log.OBSERVED, rerun_log.UNSEEN,
                                                               rerun_log.DISCARDED}


def test_the_blueprint_covers_every_scalar_series(recording):
    path, _ = recording
    logged = {e.lstrip("/") for e, c in _columns(path).items() if "Scalars:scalars" in c}
    covered = {p for paths in rerun_log.SERIES.values() for p in paths}
    assert logged and logged <= covered, logged - covered
    assert "metrics/cmd/v_mps" in covered and "metrics/cmd/w_rps" in covered  # the follower's commands


def test_cell_classes():
    target = np.array([[True, True, True, False]])
    observed = np.array([[True, False, True, False]])
    discarded = np.array([[False, True, True, True]])
    assert rerun_log.cell_classes(target, observed, discarded).tolist() == [[1, 3, 1, 0]]


def test_area_that_turns_dense_is_one_warning(tmp_path):
    from common.grid import GridMap

    rec = rr.RecordingStream("test", recording_id="x")
    rec.save(str(tmp_path / "a.rrd"))
    grid = GridMap(name="g", free=np.ones((4, 4), bool), occupied=np.zeros((4, 4), bool), resolution_m=0.1)
    log = rerun_log.MissionLogger(rec, grid)
    ring = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]])

    def areas(dense: bool) -> m.DynamicAreas:
        return m.DynamicAreas(
            stamp_s=0.0, step=0, area_ids=np.array([7]), dense=np.array([dense]), density=np.array([0.2]),
            n_obstacles=np.array([3]), area_cells=np.array([10]), polygons=[ring],
            cells=[np.zeros((0, 2), np.int32)],
        )

    for step, dense in enumerate((False, True, True, False, True)):
        log.set_time(step, 0.1 * step)
        log.log_areas(areas(dense))
    rec.flush()
    texts = _column(tmp_path / "a.rrd", "/events", "TextLog:text")
    assert [t[0] for t in texts] == ["area 7 turned dense: 3 people, 20 % occupied"] * 2
