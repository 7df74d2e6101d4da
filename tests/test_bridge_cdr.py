"""common.ros_cdr and common.sensor_model: ROS 2 CDR <-> project types, real-sensor semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common import messages as m
from common.errors import ConfigError, UserInputError
from common.geometry import Pose2D
from common.grid import GridMap
from common.maps.ros_map import load_ros_map, save_ros_map
from common.mission.convert import scan_msg, scan_of
from common.perception.visibility import visible_region
from common.ros_cdr import (
    AMCL_POSE,
    LASER_SCAN,
    OCCUPANCY_GRID,
    ODOMETRY,
    TWIST,
    CdrError,
    RosTypes,
    yaw_from_quaternion,
)
from common.scan import LaserScan
from common.sensor_model import LaserMount, invalid_counts, scan_fov_deg

RT = RosTypes("humble")


def _open_grid(size_m: float = 10.0, res: float = 0.1) -> GridMap:
    n = round(size_m / res)
    free = np.ones((n, n), dtype=bool)
    return GridMap("open", free, ~free, res)


def _half_scan(ranges: np.ndarray, mount: Pose2D, stamp: float = 12.5) -> LaserScan:
    n = ranges.shape[0]
    return LaserScan(stamp, -math.pi / 2, math.pi / n, ranges.astype(np.float32), 0.05, 20.0, mount)


# -- LaserScan: offset 180 deg laser, invalid readings, through CDR and the project's Scan ------
def test_offset_half_fov_scan_round_trips_and_sees_the_half_plane_ahead_of_the_mount():
    n = 180
    ranges = np.full(n, np.inf, dtype=np.float32)  # no return: free up to range_max
    ranges[100:130] = np.nan  # dropouts
    ranges[20:40] = 0.01  # below range_min
    mount = Pose2D(0.3, 0.2, math.pi / 2)  # laser looking left of the robot
    robot = Pose2D(5.0, 5.0, 0.0)
    scan = _half_scan(ranges, mount)

    decoded = RT.decode_scan(RT.encode_scan(scan), mount=mount)
    wire = m.decode(m.encode(scan_msg(decoded, step=3, robot=Pose2D(1.0, 2.0, 0.5))), m.Scan)
    back = scan_of(wire)
    assert back.stamp_s == pytest.approx(12.5)
    assert back.mount == mount
    assert back.beam_count == n
    assert np.isnan(back.ranges_m[100:130]).all() and np.isposinf(back.ranges_m[0])
    assert (back.ranges_m[20:40] == np.float32(0.01)).all()  # kept as they are
    assert scan_fov_deg(back) == pytest.approx(180.0, abs=1e-3)
    assert invalid_counts(back) == {"no_return": n - 50, "nan": 30, "below_min": 20}

    grid = _open_grid()
    region = visible_region(back, robot, grid=grid, range_m=3.0)
    full = region.full(grid.shape)
    xs, ys = grid.cell_centres_xy()
    lx, ly = 5.3, 5.2  # laser position; it looks along +y
    res = grid.resolution_m
    assert full.any()
    assert not full[ys < ly - res].any()  # nothing behind the laser (the robot centre is behind)
    dist = np.hypot(xs - lx, ys - ly)
    assert not full[dist > 3.0 + res].any()  # monitoring range, not the 20 m laser range
    bearing = np.arctan2(ys - ly, xs - lx) - math.pi / 2  # in the laser frame
    beam = np.floor((bearing + math.pi / 2) / (math.pi / n)).astype(int)
    inner = (dist > 0.5) & (dist < 2.5)
    for lo, hi in ((100, 130), (20, 40)):  # invalid beams see nothing (away from the sector edges)
        assert not full[inner & (beam >= lo + 2) & (beam < hi - 2)].any()
    valid = inner & (((beam >= 45) & (beam < 95)) | ((beam >= 135) & (beam < 175)))
    assert full[valid].all()  # valid no-return beams see up to r_v


def test_clockwise_scan_is_reversed_into_the_same_sweep():
    ranges = np.array([1.0, 2.0, 3.0, 4.0], dtype=np.float32)
    cw = LaserScan(0.0, 0.3, -0.1, ranges, 0.05, 10.0)
    got = RT.decode_scan(RT.encode_scan(cw))
    assert got.angle_increment_rad == pytest.approx(0.1)
    assert got.angle_min_rad == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_array_equal(got.ranges_m, ranges[::-1])
    robot = Pose2D(0.0, 0.0, 0.0)
    a = np.sort(np.round(cw.hit_points_xy(robot), 5), axis=0)
    b = np.sort(np.round(got.hit_points_xy(robot), 5), axis=0)
    np.testing.assert_allclose(a, b, atol=1e-5)


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("range_min", 5.0, "range limits"),
        ("angle_increment", 0.0, "planar sweep"),
        ("angle_increment", float("nan"), "planar sweep"),
    ],
)
def test_bad_scan_values_raise_one_cdr_error(field, value, words):
    scan = LaserScan(0.0, -1.0, 0.1, np.ones(5, np.float32), 0.1, 4.0)
    msg = RT.store.deserialize_cdr(RT.encode_scan(scan), LASER_SCAN)
    setattr(msg, field, value)
    raw = bytes(RT.store.serialize_cdr(msg, LASER_SCAN))
    with pytest.raises(CdrError, match=words):
        RT.decode_scan(raw)


def test_empty_scan_is_refused():
    scan = LaserScan(0.0, -1.0, 0.1, np.ones(5, np.float32), 0.1, 4.0)
    msg = RT.store.deserialize_cdr(RT.encode_scan(scan), LASER_SCAN)
    msg.ranges = np.zeros(0, np.float32)
    with pytest.raises(CdrError, match="ranges"):
        RT.decode_scan(bytes(RT.store.serialize_cdr(msg, LASER_SCAN)))


# -- poses and twists ----------------------------------------------------------------------------
def test_yaw_from_quaternion_known_answers():
    assert yaw_from_quaternion(0, 0, 0, 1) == 0.0
    assert yaw_from_quaternion(0, 0, math.sin(0.5), math.cos(0.5)) == pytest.approx(1.0)
    assert yaw_from_quaternion(0, 0, 2 * math.sin(-1), 2 * math.cos(-1)) == pytest.approx(-2.0)  # not unit
    with pytest.raises(CdrError, match="rotation"):
        yaw_from_quaternion(0, 0, 0, 0)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-1e4, 1e4), y=st.floats(-1e4, 1e4), yaw=st.floats(-math.pi, math.pi - 1e-9),
    v=st.floats(-3, 3), w=st.floats(-5, 5), stamp=st.floats(0, 1e9),
)
def test_odometry_and_amcl_round_trip(x, y, yaw, v, w, stamp):
    got = RT.decode_odometry(RT.encode_odometry(Pose2D(x, y, yaw), stamp, v, w))
    assert got.pose.x_m == x and got.pose.y_m == y
    assert math.remainder(got.pose.yaw_rad - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert got.velocity == (v, w)
    assert got.stamp_s == pytest.approx(stamp, abs=2e-9 * max(1.0, stamp))
    amcl = RT.decode_pose_cov(RT.encode_pose_cov(Pose2D(x, y, yaw), stamp))
    assert amcl.velocity is None and amcl.pose.x_m == x
    assert math.remainder(amcl.pose.yaw_rad - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_odometry_with_a_nan_position_is_refused():
    msg = RT.store.deserialize_cdr(RT.encode_odometry(Pose2D(1, 2, 0), 1.0, 0, 0), ODOMETRY)
    msg.pose.pose.position.x = float("nan")
    with pytest.raises(CdrError, match="not finite"):
        RT.decode_odometry(bytes(RT.store.serialize_cdr(msg, ODOMETRY)))


def test_twist_is_linear_x_and_angular_z():
    raw = RT.encode_twist(0.25, -0.5)
    assert len(raw) == 4 + 6 * 8  # header + two Vector3 of float64
    msg = RT.store.deserialize_cdr(raw, TWIST)
    assert (msg.linear.x, msg.linear.y, msg.linear.z) == (0.25, 0.0, 0.0)
    assert (msg.angular.x, msg.angular.y, msg.angular.z) == (0.0, 0.0, -0.5)
    assert RT.decode_twist(RT.encode_twist(0.0, 0.0)) == (0.0, 0.0)
    with pytest.raises(CdrError):
        RT.encode_twist(float("inf"), 0.0)


def test_distros_share_these_definitions_and_others_are_refused():
    jazzy = RosTypes("jazzy")
    raw = RT.encode_odometry(Pose2D(1, 2, 0.5), 3.0, 0.1, 0.2)
    assert jazzy.decode_odometry(raw) == RT.decode_odometry(raw)
    with pytest.raises(UserInputError, match="distro"):
        RosTypes("noetic")


# -- OccupancyGrid ---------------------------------------------------------------------------------
def test_occupancy_grid_rows_start_at_the_origin_and_keep_unknown_and_yaw():
    free = np.ones((4, 6), dtype=bool)
    occ = np.zeros((4, 6), dtype=bool)
    occ[0, 0] = True  # the cell at the origin (lowest y)
    free[0, 0] = False
    free[3, 5] = False  # unknown at the far corner
    grid = GridMap("g", free, occ, 0.25, (1.0, -2.0), 0.3)
    got = RT.decode_occupancy_grid(RT.encode_occupancy_grid(grid), name="g")
    np.testing.assert_array_equal(got.free, free)
    np.testing.assert_array_equal(got.occupied, occ)
    assert got.resolution_m == 0.25 and got.origin_xy_m == (1.0, -2.0)
    assert got.origin_yaw_rad == pytest.approx(0.3)
    corner = got.points_from_cells(np.array([[0, 0]]))
    assert not got.is_free_point(corner[0])
    msg = RT.store.deserialize_cdr(RT.encode_occupancy_grid(grid), OCCUPANCY_GRID)
    assert msg.data[0] == 100 and msg.data[-1] == -1 and msg.data[1] == 0  # row-major from the origin


def test_occupancy_grid_thresholds_and_bad_grids():
    grid = GridMap("g", np.ones((3, 3), bool), np.zeros((3, 3), bool), 0.1)
    msg = RT.store.deserialize_cdr(RT.encode_occupancy_grid(grid), OCCUPANCY_GRID)
    msg.data = np.array([0, 24, 25, 50, 65, 66, 100, -1, 10], dtype=np.int8)
    got = RT.decode_occupancy_grid(bytes(RT.store.serialize_cdr(msg, OCCUPANCY_GRID)))
    assert got.free.ravel().tolist() == [True, True, False, False, False, False, False, False, True]
    assert got.occupied.ravel().tolist() == [False, False, False, False, False, True, True, False, False]
    msg.data = np.array([0] * 8, dtype=np.int8)
    with pytest.raises(CdrError, match="expected width x height"):
        RT.decode_occupancy_grid(bytes(RT.store.serialize_cdr(msg, OCCUPANCY_GRID)))
    msg.data = np.array([0] * 8 + [-7], dtype=np.int8)
    with pytest.raises(CdrError, match="cannot be used"):
        RT.decode_occupancy_grid(bytes(RT.store.serialize_cdr(msg, OCCUPANCY_GRID)))


def test_map_from_the_robot_equals_the_map_server_file_of_the_same_map(tmp_path):
    from fake_ros_robot import room_grid  # tests/ is on sys.path (pytest prepend mode)

    room = room_grid(0.05)
    save_ros_map(room, tmp_path / "room.yaml")
    from_file = load_ros_map(tmp_path / "room.yaml")
    from_topic = RT.decode_occupancy_grid(RT.encode_occupancy_grid(from_file), name="room")
    np.testing.assert_array_equal(from_topic.free, from_file.free)
    np.testing.assert_array_equal(from_topic.occupied, from_file.occupied)
    assert from_topic.resolution_m == from_file.resolution_m == 0.05  # float32 on the wire, read back as 0.05
    assert from_topic.origin_xy_m == from_file.origin_xy_m
    np.testing.assert_array_equal(from_file.free, room.free)


# -- fuzz: bad bytes are one CdrError, never another exception -------------------------------------
_DECODERS = {
    LASER_SCAN: RT.decode_scan,
    ODOMETRY: RT.decode_odometry,
    AMCL_POSE: RT.decode_pose_cov,
    TWIST: RT.decode_twist,
    OCCUPANCY_GRID: RT.decode_occupancy_grid,
}
_VALID = {
    LASER_SCAN: RT.encode_scan(LaserScan(1.0, -1.0, 0.5, np.array([1, np.inf, np.nan, 2], np.float32))),
    ODOMETRY: RT.encode_odometry(Pose2D(1, 2, 3), 4.0, 0.1, 0.2),
    AMCL_POSE: RT.encode_pose_cov(Pose2D(1, 2, 3), 4.0),
    TWIST: RT.encode_twist(0.1, 0.2),
    OCCUPANCY_GRID: RT.encode_occupancy_grid(_open_grid(0.5)),
}


def _decode_or_cdr_error(typename: str, data: bytes) -> None:
    try:
        _DECODERS[typename](data)
    except CdrError as exc:
        text = str(exc)
        assert text and "\n" not in text
    # any other exception fails the test


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(typename=st.sampled_from(sorted(_DECODERS)), data=st.binary(max_size=200))
def test_random_bytes_raise_cdr_error_only(typename, data):
    _decode_or_cdr_error(typename, data)
    _decode_or_cdr_error(typename, b"\x00\x01\x00\x00" + data)  # valid header, random body


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(typename=st.sampled_from(sorted(_VALID)), data=st.data())
def test_mutated_payloads_raise_cdr_error_only(typename, data):
    raw = bytearray(_VALID[typename])
    n_flips = data.draw(st.integers(0, 4))
    for _ in range(n_flips):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw)))
    _decode_or_cdr_error(typename, bytes(raw[:cut]))


def test_non_bytes_payload_is_refused():
    with pytest.raises(CdrError, match="must be bytes"):
        RT.decode_twist("not bytes")  # type: ignore[arg-type]


# -- sensor model ------------------------------------------------------------------------------------
def test_laser_mount_validates():
    assert LaserMount(0.1, -0.05, 0.2).pose == Pose2D(0.1, -0.05, 0.2)
    for bad in ((float("nan"), 0, 0), (0, 0, float("inf")), (6.0, 0, 0), ("0", 0, 0)):
        with pytest.raises(ConfigError):
            LaserMount(*bad)


# -- TwistStamped, TF, and the RViz messages, on both type stores --------------------------------
@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_twist_stamped_round_trip_and_a_plain_twist_is_not_one(distro):
    rt = RosTypes(distro)
    data = rt.encode_twist_stamped(0.25, -0.5, 1234.5, frame_id="base_link")
    assert rt.decode_twist_stamped(data) == (0.25, -0.5, 1234.5, "base_link")
    with pytest.raises(CdrError):
        rt.decode_twist_stamped(rt.encode_twist(0.25, -0.5))
    with pytest.raises(CdrError):
        rt.encode_twist_stamped(float("nan"), 0.0, 1.0)


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_tf_round_trip_and_the_tree_composes_map_odom_base(distro):
    from common.ros_tf import TfTree, Transform2D

    rt = RosTypes(distro)
    map_odom = Transform2D("map", "odom", Pose2D(1.0, 2.0, math.pi / 2), 10.0)
    odom_base = [Transform2D("odom", "base_link", Pose2D(0.1 * k, 0.0, 0.0), 10.0 + 0.1 * k)
                 for k in range(5)]
    decoded = rt.decode_tf(rt.encode_tf([map_odom, *odom_base]))
    assert [(t.parent, t.child) for t in decoded][:2] == [("map", "odom"), ("odom", "base_link")]
    assert decoded[0].pose.yaw_rad == pytest.approx(math.pi / 2)
    tree = TfTree()
    for tf in decoded:
        tree.add(tf)
    tree.add(Transform2D("/base_link", "laser", Pose2D(0.1, 0.05, 0.0), 0.0), static=True)
    p = tree.lookup("map", "base_link")  # the newest: 0.4 m along odom x = map y
    assert (p.x_m, p.y_m, p.yaw_rad) == pytest.approx((1.0, 2.4, math.pi / 2))
    p = tree.lookup("map", "base_link", 10.12)  # the odom sample nearest 10.12 s: 10.1
    assert (p.x_m, p.y_m) == pytest.approx((1.0, 2.1))
    laser = tree.lookup("map", "laser")
    assert (laser.x_m, laser.y_m) == pytest.approx((1.0 - 0.05, 2.4 + 0.1))
    assert tree.is_static_chain("base_link", "laser") and not tree.is_static_chain("map", "laser")
    assert tree.lookup("base_link", "laser") == Pose2D(0.1, 0.05, 0.0)
    assert tree.lookup("map", "camera") is None
    assert tree.newest_stamp("odom", "base_link") == pytest.approx(10.4)


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_path_goal_and_area_markers_round_trip(distro):
    rt = RosTypes(distro)
    path = rt.decode_path(rt.encode_path(np.array([[0.0, 0.0], [1.0, 1.0]]), 5.0, frame_id="map"))
    assert path.frame_id == "map" and path.stamp_s == 5.0
    np.testing.assert_allclose(path.poses, [[0, 0, math.pi / 4], [1, 1, math.pi / 4]])
    assert rt.decode_path(rt.encode_path(np.zeros((0, 2)), 1.0)).poses.shape == (0, 3)  # an empty path
    pose, stamp, frame = rt.decode_pose_stamped(rt.encode_pose_stamped(Pose2D(3.0, 4.0, 0.5), 2.0))
    assert (pose.x_m, pose.y_m, stamp, frame) == (3.0, 4.0, 2.0, "map")
    ring = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]])
    markers = rt.decode_marker_array(rt.encode_area_markers([ring, ring + 5], [False, True], 7.0))
    assert [(mk.action, mk.type) for mk in markers] == [(3, 0), (0, 4), (0, 4)]
    assert [mk.id for mk in markers[1:]] == [0, 1] and {mk.ns for mk in markers} == {"mada_dynamic_areas"}
    np.testing.assert_allclose(markers[2].points_xy, np.vstack([ring + 5, ring[:1] + 5]))
    assert markers[1].rgba != markers[2].rgba
    assert len(rt.decode_marker_array(rt.encode_area_markers([], [], 7.0))) == 1  # only DELETEALL
