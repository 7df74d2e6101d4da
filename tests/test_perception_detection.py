"""Alg. 3 line 1: visible obstacles are the returns the static map does not explain."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import distance_transform_edt
from test_perception_support import cast_scan, room_grid

from common.errors import ConfigError
from common.geometry import Pose2D
from common.grid import GridMap
from common.perception.detection import DetectionConfig, detect_obstacles
from common.scan import LaserScan


def d_so(grid: GridMap) -> np.ndarray:
    return distance_transform_edt(grid.free) * grid.resolution_m


STATIC = room_grid(40, 60, 0.1)
D_SO = d_so(STATIC)


def test_box_in_free_space_is_found_and_walls_ignored():
    # truth has a 0.4 x 0.4 box at x in [3.0, 3.4), y in [2.0, 2.4); the static map does not
    truth = room_grid(40, 60, 0.1, boxes=[(20, 24, 30, 34)])
    pose = Pose2D(1.0, 1.0, 0.0)
    det = detect_obstacles(cast_scan(truth, pose), pose, grid=STATIC, d_so_m=D_SO, cfg=DetectionConfig())
    assert det.count == 1
    assert np.hypot(*(det.centroids_xy[0] - [3.2, 2.2])) < 0.25
    assert det.points_xy.shape[0] >= 10 and (det.labels == 0).all()
    # every dynamic return is on the box's faces
    p = det.points_xy
    assert ((p[:, 0] > 2.95) & (p[:, 0] < 3.45) & (p[:, 1] > 1.95) & (p[:, 1] < 2.45)).all()
    # the same scan without the box: nothing
    empty = detect_obstacles(cast_scan(STATIC, pose), pose, grid=STATIC, d_so_m=D_SO)
    assert empty.count == 0 and empty.points_xy.shape[0] == 0


def test_person_centre_is_placed_behind_the_near_face():
    pose = Pose2D(1.0, 2.0, 0.0)
    det = detect_obstacles(cast_scan(STATIC, pose, n_beams=1440, discs_xy=[(3.5, 2.0)]), pose, grid=STATIC,
                           d_so_m=D_SO)
    assert det.count == 1
    c = det.centroids_xy[0]
    assert abs(c[0] - 3.5) < 0.05 and abs(c[1] - 2.0) < 0.02
    assert det.radii_m[0] == pytest.approx(0.3, abs=0.02)
    mean = det.points_xy.mean(axis=0)
    assert mean[0] < 3.3  # the raw returns are on the near face


def test_two_people_two_clusters_and_noise_dropped():
    pose = Pose2D(1.0, 2.0, 0.0)
    scan = cast_scan(STATIC, pose, discs_xy=[(3.0, 1.0), (3.0, 3.0)])
    det = detect_obstacles(scan, pose, grid=STATIC, d_so_m=D_SO)
    assert det.count == 2
    order = np.argsort(det.centroids_xy[:, 1])
    np.testing.assert_allclose(det.centroids_xy[order], [[3.0, 1.0], [3.0, 3.0]], atol=0.06)
    # a single stray return in free space is noise with min_points=2
    r = np.full(360, np.inf, dtype=np.float32)
    r[180] = 1.5  # straight ahead (+x)
    stray = LaserScan(0.0, -math.pi, 2 * math.pi / 360, r)
    d1 = detect_obstacles(stray, pose, grid=STATIC, d_so_m=D_SO)
    assert d1.count == 0 and d1.points_xy.shape[0] == 1 and d1.labels[0] == -1
    d2 = detect_obstacles(stray, pose, grid=STATIC, d_so_m=D_SO, cfg=DetectionConfig(min_points=1))
    assert d2.count == 1 and d2.radii_m[0] == pytest.approx(0.3)


def test_cluster_across_the_scan_seam_is_one_obstacle():
    pose = Pose2D(3.5, 2.0, 0.0)
    scan = cast_scan(STATIC, pose, discs_xy=[(2.0, 2.0)])  # straight behind: beams -pi and +pi
    assert np.isfinite(scan.ranges_m[0]) and np.isfinite(scan.ranges_m[-1])
    det = detect_obstacles(scan, pose, grid=STATIC, d_so_m=D_SO)
    assert det.count == 1
    np.testing.assert_allclose(det.centroids_xy[0], [2.0, 2.0], atol=0.06)


def test_static_tolerance_separates_wall_from_person():
    pose = Pose2D(1.0, 2.0, 0.0)
    close = cast_scan(STATIC, pose, discs_xy=[(5.5, 2.0)], disc_radius_m=0.3)  # 0.4-0.7 m off the wall
    loose, tight = DetectionConfig(static_tolerance_m=0.8), DetectionConfig(static_tolerance_m=0.05)
    det = detect_obstacles(close, pose, grid=STATIC, d_so_m=D_SO, cfg=loose)
    assert det.count == 0
    det = detect_obstacles(close, pose, grid=STATIC, d_so_m=D_SO, cfg=tight)
    assert det.count == 1


def test_bad_inputs():
    with pytest.raises(ConfigError):
        DetectionConfig(cluster_gap_m=0.0)
    with pytest.raises(ConfigError):
        DetectionConfig(max_radius_m=0.1)
    with pytest.raises(ConfigError):
        DetectionConfig(min_points=0)
    with pytest.raises(ValueError):
        pose = Pose2D(1, 1, 0)
        detect_obstacles(cast_scan(STATIC, pose), pose, grid=STATIC, d_so_m=np.zeros((3, 3)))


@settings(max_examples=30, deadline=None)
@given(x=st.floats(0.4, 5.5), y=st.floats(0.4, 3.5), yaw=st.floats(-math.pi, math.pi),
       fov=st.sampled_from([math.pi, 1.5 * math.pi, 2 * math.pi]))
def test_no_people_no_detections(x, y, yaw, fov):
    grid = room_grid(40, 60, 0.1, boxes=[(10, 14, 20, 30)])
    pose = Pose2D(x, y, yaw)
    if not grid.is_free_point(pose.xy):
        return
    scan = cast_scan(grid, pose, n_beams=360, fov_rad=fov)
    det = detect_obstacles(scan, pose, grid=grid, d_so_m=d_so(grid))
    assert det.count == 0 and det.points_xy.shape[0] == 0
