"""Scan -> x_v, x_vo -> tracks -> dynamic areas, end to end on a ray-cast room (Alg. 3)."""

from __future__ import annotations

import shapely
from scipy.ndimage import distance_transform_edt
from test_perception_support import cast_scan, room_grid

from common.geometry import Pose2D
from common.perception import (
    DetectionConfig,
    DynamicAreaBuilder,
    DynamicAreaConfig,
    ObservedMap,
    Tracker,
    TrackerConfig,
    detect_obstacles,
    visible_region,
)


def test_a_walking_person_becomes_one_track_and_one_area():
    grid = room_grid(40, 80, 0.1)  # 8 m x 4 m
    d_so = distance_transform_edt(grid.free) * grid.resolution_m
    robot = Pose2D(1.0, 1.0, 0.0)
    tracker = Tracker(TrackerConfig())
    builder = DynamicAreaBuilder(grid, DynamicAreaConfig(memory_mode="forget_empty_areas", o_th=0.1))
    observed = ObservedMap(grid, grid.free)
    dt = 0.1
    for k in range(25):
        t = k * dt
        person = (3.0 + 0.6 * t, 2.5)  # 0.6 m/s along +x
        scan = cast_scan(grid, robot, n_beams=720, range_max_m=10.0, discs_xy=[person], stamp_s=t)
        region = visible_region(scan, robot, grid=grid, range_m=10.0)
        observed.update(region)
        det = detect_obstacles(scan, robot, grid=grid, d_so_m=d_so, cfg=DetectionConfig())
        assert det.count == 1
        tracks = tracker.update(det, stamp_s=t, region=region)
        areas = builder.update(tracks, region=region)
    assert [tr.track_id for tr in tracks] == [0]
    trk = tracks[0]
    assert abs(trk.velocity_xy[0] - 0.6) < 0.1 and abs(trk.velocity_xy[1]) < 0.1
    assert len(areas) == 1
    a = areas[0]
    assert a.track_ids == (0,) and a.n_obstacles == 1 and a.in_sight
    walked = trk.trajectory_xy
    assert shapely.contains_xy(a.polygon.buffer(1e-6), walked[:, 0], walked[:, 1]).all()
    assert 0.15 < a.density < 0.5 and a.dense
    # the person moved, so what it hid at first was seen later: the whole room is monitored
    assert observed.monitored_ratio > 0.99

    # the person leaves the room unseen (vanishes): the area is seen empty and hidden in mode (ii)
    for k in range(25, 30):
        t = k * dt
        scan = cast_scan(grid, robot, n_beams=720, range_max_m=10.0, stamp_s=t)
        region = visible_region(scan, robot, grid=grid, range_m=10.0)
        det = detect_obstacles(scan, robot, grid=grid, d_so_m=d_so)
        tracks = tracker.update(det, stamp_s=t, region=region)
        areas = builder.update(tracks, region=region)
    assert not tracks[0].alive
    assert areas == () and len(builder.hidden_areas) == 1
