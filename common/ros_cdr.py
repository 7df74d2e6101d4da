"""ROS 2 CDR payloads <-> the project's types, for a robot behind zenoh-bridge-ros2dds.

The paper runs MADA on a real Turtlebot under ROS (Marchukov & Montano, Sec. 8 and 8.5: Hokuyo
lidar 20 m / 180 deg, AMCL localisation, v_r = 5 m). zenoh-bridge-ros2dds routes each ROS topic
to a Zenoh key with the message's raw CDR bytes (4-byte encapsulation header + body); this
module turns those bytes into what the stack consumes and back, with the message definitions of
the ``rosbags`` typestores (ROS 2 Humble or Jazzy):

- ``sensor_msgs/msg/LaserScan``  -> ``common.scan.LaserScan`` (stamp from the header, ``mount``
  given by the caller, invalid readings kept as they are: inf / NaN / below range_min);
- ``nav_msgs/msg/Odometry`` and ``geometry_msgs/msg/PoseWithCovarianceStamped`` -> ``RobotState``
  (``Pose2D`` with the yaw of the quaternion, stamp, and (v, w) from the twist when present);
- ``nav_msgs/msg/OccupancyGrid``  -> ``GridMap`` (via ``grid_from_occupancy``: row-major data,
  row 0 at the origin = lowest y; origin pose with the yaw of its quaternion);
- ``geometry_msgs/msg/Twist`` and ``TwistStamped`` (Jazzy's default for diff_drive_controller
  and Nav2: header stamp and frame ``base_link``) from (v, w);
- ``tf2_msgs/msg/TFMessage`` (``/tf``, ``/tf_static``) -> planar ``common.ros_tf.Transform2D``;
- back to the robot, for RViz: ``nav_msgs/msg/Path`` (the planned path, each pose heading along
  the path), ``geometry_msgs/msg/PoseStamped`` (the goal) and ``visualization_msgs/msg/MarkerArray``
  (the dynamic areas of Sec. 7.2.1 as closed line strips, dense red, the others orange, after a
  DELETEALL so that areas that vanished disappear);
- the encoders and decoders a test robot needs.

Every bad payload raises ``CdrError`` (a ``UserInputError``) with one sentence, never another
exception. Pure module: no zenoh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from rosbags.typesys import Stores, get_typestore

from common.errors import UserInputError
from common.geometry import Pose2D, wrap_angle_rad
from common.grid import GridMap
from common.maps.ros_map import grid_from_occupancy
from common.ros_tf import Transform2D
from common.scan import LaserScan

__all__ = [
    "AMCL_POSE",
    "DISTROS",
    "LASER_SCAN",
    "MARKER_ARRAY",
    "OCCUPANCY_GRID",
    "ODOMETRY",
    "PATH",
    "POSE_STAMPED",
    "TF_MESSAGE",
    "TWIST",
    "TWIST_STAMPED",
    "AreaMarker",
    "CdrError",
    "RobotState",
    "RosTypes",
    "StampedPath",
    "yaw_from_quaternion",
]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
AMCL_POSE = "geometry_msgs/msg/PoseWithCovarianceStamped"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
PATH = "nav_msgs/msg/Path"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
MARKER = "visualization_msgs/msg/Marker"
DENSE_RGBA = (0.9, 0.1, 0.1, 0.9)  # dense dynamic areas: red (as in the Rerun recordings)
SPARSE_RGBA = (1.0, 0.6, 0.0, 0.9)  # the other dynamic areas: orange
MAX_TRANSFORMS = 10_000  # transforms in one TFMessage
DISTROS = MappingProxyType({"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY})
MAX_CDR_BYTES = 10**8  # a payload larger than this is refused before parsing
MAX_SCAN_BEAMS = 100_000  # more beams than any planar lidar
MAX_GRID_CELLS = 200_000_000
_CENTRE = Pose2D(0.0, 0.0, 0.0)  # a laser at the robot centre


_NUMPY = MappingProxyType({
    "int8": np.int8, "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
    "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64, "float32": np.float32,
    "float64": np.float64, "byte": np.uint8, "char": np.uint8, "octet": np.uint8})


class CdrError(UserInputError):
    """A payload that is not a valid CDR message of the expected ROS type."""


@dataclass(frozen=True)
class RobotState:
    """A robot pose from odometry / AMCL: where, when, and how fast (if the message says)."""

    pose: Pose2D  # position and heading in the message's frame
    stamp_s: float  # header stamp, seconds
    velocity: tuple[float, float] | None  # (v m/s, w rad/s) from the twist; None without one


@dataclass(frozen=True)
class StampedPath:
    """A decoded nav_msgs/Path: frame, stamp and the poses (x, y, yaw) in order."""

    frame_id: str
    stamp_s: float
    poses: np.ndarray  # float64 [N, 3]


@dataclass(frozen=True)
class AreaMarker:
    """One decoded visualization_msgs/Marker of the dynamic-area array."""

    ns: str
    id: int
    type: int  # Marker.LINE_STRIP (4) for an area, DELETEALL markers have action 3
    action: int
    frame_id: str
    stamp_s: float
    points_xy: np.ndarray  # float64 [N, 2]
    rgba: tuple[float, float, float, float]


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rotation about z) of a quaternion; raises CdrError when it is not a rotation."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and n > 1e-9):
        raise CdrError(f"orientation quaternion ({x}, {y}, {z}, {w}) is not a rotation")
    x, y, z, w = x / n, y / n, z / n, w / n
    return float(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def _short(typename: str) -> str:
    return typename.rsplit("/", 1)[-1]


def _stamp_s(header) -> float:
    t = header.stamp
    return float(t.sec) + 1e-9 * float(t.nanosec)


def _finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


class RosTypes:
    """CDR codec of the few ROS 2 messages the bridge needs, for one distro."""

    def __init__(self, distro: str = "humble") -> None:
        if distro not in DISTROS:
            raise CdrError(f"ROS distro must be one of {', '.join(DISTROS)}, got {distro!r}")
        self.distro = distro
        self.store = get_typestore(DISTROS[distro])
        self._t = self.store.types

    # -- low level ----------------------------------------------------------------------------
    def _decode(self, data: object, typename: str):
        name = _short(typename)
        if not isinstance(data, bytes | bytearray | memoryview):
            raise CdrError(f"{name} payload must be bytes, got {type(data).__name__}")
        raw = bytes(data)
        if len(raw) > MAX_CDR_BYTES:
            raise CdrError(f"{name} payload has {len(raw)} bytes, more than the limit {MAX_CDR_BYTES}")
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise CdrError(f"{name} payload does not start with a CDR encapsulation header")
        try:
            return self.store.deserialize_cdr(raw, typename)
        except Exception as exc:  # rosbags raises SerdeError, struct/numpy/unicode errors, ...
            why = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            raise CdrError(f"{name} payload is not valid CDR ({why[:200]})") from None

    def _encode(self, msg: object, typename: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, typename))

    def _header(self, stamp_s: float, frame_id: str):
        sec = math.floor(stamp_s)
        nsec = min(round((stamp_s - sec) * 1e9), 999_999_999)
        t = self._t["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=int(nsec))
        return self._t["std_msgs/msg/Header"](stamp=t, frame_id=frame_id)

    def _pose_msg(self, pose: Pose2D):
        t = self._t
        half = 0.5 * pose.yaw_rad
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(pose.x_m), y=float(pose.y_m), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
        )

    def _vector3(self, x: float, y: float, z: float):
        return self._t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    @staticmethod
    def _pose2d(pose, what: str) -> Pose2D:
        p, q = pose.position, pose.orientation
        if not _finite(p.x, p.y):
            raise CdrError(f"{what} position ({p.x}, {p.y}) is not finite")
        try:
            yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
        except CdrError as exc:
            raise CdrError(f"{what}: {exc}") from None
        return Pose2D(float(p.x), float(p.y), yaw)

    # -- LaserScan ----------------------------------------------------------------------------
    def decode_scan(self, data: bytes, *, mount: Pose2D = _CENTRE) -> LaserScan:
        """A LaserScan with the sweep of the message (count from the ranges) and the given mount.

        A clockwise sweep (negative increment) is reversed into the equivalent counter-clockwise one.
        """
        return self.decode_scan_framed(data, mount=mount)[0]

    def decode_scan_framed(self, data: bytes, *, mount: Pose2D = _CENTRE) -> tuple[LaserScan, str]:
        """``decode_scan`` and the scan's frame id (the laser frame, to look its mount up in TF)."""
        msg = self._decode(data, LASER_SCAN)
        ranges = np.array(msg.ranges, dtype=np.float32)
        n = int(ranges.shape[0])
        a0, inc = float(msg.angle_min), float(msg.angle_increment)
        rmin, rmax = float(msg.range_min), float(msg.range_max)
        stamp = _stamp_s(msg.header)
        if not 1 <= n <= MAX_SCAN_BEAMS:
            raise CdrError(f"LaserScan has {n} ranges, expected 1..{MAX_SCAN_BEAMS}")
        if not (_finite(a0, inc) and inc != 0.0 and abs(inc) * n <= 2.0 * math.pi + 1e-3):
            raise CdrError(f"LaserScan angles (min {a0}, increment {inc}, {n} beams) are not a planar sweep")
        if not (_finite(rmin, rmax) and 0.0 <= rmin < rmax):
            raise CdrError(f"LaserScan range limits must satisfy 0 <= min < max, got {rmin}, {rmax}")
        if not math.isfinite(stamp):
            raise CdrError("LaserScan header stamp is not finite")
        if inc < 0.0:
            a0, inc, ranges = a0 + inc * (n - 1), -inc, np.ascontiguousarray(ranges[::-1])
        scan = LaserScan(
            stamp_s=stamp,
            angle_min_rad=float(wrap_angle_rad(a0)),
            angle_increment_rad=inc,
            ranges_m=ranges,
            range_min_m=rmin,
            range_max_m=rmax,
            mount=mount,
        )
        return scan, str(msg.header.frame_id)

    def encode_scan(self, scan: LaserScan, *, frame_id: str = "laser", scan_time_s: float = 0.1) -> bytes:
        n = scan.beam_count
        msg = self._t[LASER_SCAN](
            header=self._header(scan.stamp_s, frame_id),
            angle_min=float(scan.angle_min_rad),
            angle_max=float(scan.angle_min_rad + scan.angle_increment_rad * max(n - 1, 0)),
            angle_increment=float(scan.angle_increment_rad),
            time_increment=0.0,
            scan_time=float(scan_time_s),
            range_min=float(scan.range_min_m),
            range_max=float(scan.range_max_m),
            ranges=np.ascontiguousarray(scan.ranges_m, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )
        return self._encode(msg, LASER_SCAN)

    # -- Odometry / AMCL pose -----------------------------------------------------------------
    def decode_odometry(self, data: bytes) -> RobotState:
        """Pose (odom frame), stamp and (v, w) = (twist.linear.x, twist.angular.z)."""
        msg = self._decode(data, ODOMETRY)
        pose = self._pose2d(msg.pose.pose, "Odometry pose")
        v, w = float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z)
        stamp = _stamp_s(msg.header)
        if not _finite(v, w, stamp):
            raise CdrError(f"Odometry twist ({v}, {w}) or stamp is not finite")
        return RobotState(pose, stamp, (v, w))

    def decode_pose_cov(self, data: bytes) -> RobotState:
        """PoseWithCovarianceStamped (AMCL, map frame): pose and stamp, no velocity."""
        msg = self._decode(data, AMCL_POSE)
        pose = self._pose2d(msg.pose.pose, "PoseWithCovarianceStamped pose")
        stamp = _stamp_s(msg.header)
        if not math.isfinite(stamp):
            raise CdrError("PoseWithCovarianceStamped header stamp is not finite")
        return RobotState(pose, stamp, None)

    def encode_odometry(self, pose: Pose2D, stamp_s: float, v_mps: float, w_rps: float, *,
                        frame_id: str = "odom", child_frame_id: str = "base_link") -> bytes:
        t = self._t
        msg = t[ODOMETRY](
            header=self._header(stamp_s, frame_id),
            child_frame_id=child_frame_id,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self._pose_msg(pose), covariance=np.zeros(36, dtype=np.float64)
            ),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t[TWIST](linear=self._vector3(v_mps, 0, 0), angular=self._vector3(0, 0, w_rps)),
                covariance=np.zeros(36, dtype=np.float64),
            ),
        )
        return self._encode(msg, ODOMETRY)

    def encode_pose_cov(self, pose: Pose2D, stamp_s: float, *, frame_id: str = "map") -> bytes:
        t = self._t
        msg = t[AMCL_POSE](
            header=self._header(stamp_s, frame_id),
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self._pose_msg(pose), covariance=np.zeros(36, dtype=np.float64)
            ),
        )
        return self._encode(msg, AMCL_POSE)

    def _zero(self, typename: str):
        """A message of ``typename`` with every field zero / empty (fields differ between distros)."""
        from rosbags.interfaces import Nodetype

        def value(kind, spec):
            if kind == Nodetype.BASE:
                base = spec[0]
                if base == "string":
                    return ""
                if base == "bool":
                    return False
                return 0.0 if base.startswith("float") else 0
            if kind == Nodetype.NAME:
                return self._zero(spec)
            (sub_kind, sub_spec), n = spec
            numeric = sub_kind == Nodetype.BASE and sub_spec[0] not in ("string", "bool")
            if kind == Nodetype.ARRAY:
                if numeric:
                    return np.zeros(n, dtype=_NUMPY[sub_spec[0]])
                return [value(sub_kind, sub_spec) for _ in range(n)]
            return np.zeros(0, dtype=_NUMPY[sub_spec[0]]) if numeric else []

        _, fields = self.store.fielddefs[typename]
        return self._t[typename](**{name: value(kind, spec) for name, (kind, spec) in fields})

    # -- Twist --------------------------------------------------------------------------------
    def encode_twist(self, v_mps: float, w_rps: float) -> bytes:
        """geometry_msgs/msg/Twist with linear.x = v and angular.z = w (the rest 0)."""
        if not _finite(v_mps, w_rps):
            raise CdrError(f"Twist values must be finite, got ({v_mps}, {w_rps})")
        msg = self._t[TWIST](linear=self._vector3(v_mps, 0, 0), angular=self._vector3(0, 0, w_rps))
        return self._encode(msg, TWIST)

    def decode_twist(self, data: bytes) -> tuple[float, float]:
        msg = self._decode(data, TWIST)
        v, w = float(msg.linear.x), float(msg.angular.z)
        if not _finite(v, w):
            raise CdrError(f"Twist values must be finite, got ({v}, {w})")
        return v, w

    def encode_twist_stamped(self, v_mps: float, w_rps: float, stamp_s: float, *,
                             frame_id: str = "base_link") -> bytes:
        """geometry_msgs/msg/TwistStamped: the Twist of (v, w) in ``frame_id``, stamped."""
        if not _finite(v_mps, w_rps, stamp_s):
            raise CdrError(f"TwistStamped values must be finite, got ({v_mps}, {w_rps}) at {stamp_s}")
        twist = self._t[TWIST](linear=self._vector3(v_mps, 0, 0), angular=self._vector3(0, 0, w_rps))
        msg = self._t[TWIST_STAMPED](header=self._header(max(stamp_s, 0.0), frame_id), twist=twist)
        return self._encode(msg, TWIST_STAMPED)

    def decode_twist_stamped(self, data: bytes) -> tuple[float, float, float, str]:
        """(v, w, stamp, frame_id) of a TwistStamped."""
        msg = self._decode(data, TWIST_STAMPED)
        v, w, stamp = float(msg.twist.linear.x), float(msg.twist.angular.z), _stamp_s(msg.header)
        if not _finite(v, w, stamp):
            raise CdrError(f"TwistStamped values must be finite, got ({v}, {w}) at {stamp}")
        return v, w, stamp, str(msg.header.frame_id)

    # -- TF -----------------------------------------------------------------------------------
    def decode_tf(self, data: bytes) -> list[Transform2D]:
        """The transforms of a tf2_msgs/TFMessage, planar (x, y, yaw); bad ones raise CdrError."""
        msg = self._decode(data, TF_MESSAGE)
        if len(msg.transforms) > MAX_TRANSFORMS:
            raise CdrError(f"TFMessage has {len(msg.transforms)} transforms, more than {MAX_TRANSFORMS}")
        out = []
        for tf in msg.transforms:
            tr, q = tf.transform.translation, tf.transform.rotation
            if not _finite(tr.x, tr.y):
                raise CdrError(f"transform {tf.header.frame_id} -> {tf.child_frame_id} is not finite")
            try:
                yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
            except CdrError as exc:
                raise CdrError(f"transform {tf.header.frame_id} -> {tf.child_frame_id}: {exc}") from None
            stamp = _stamp_s(tf.header)
            if not math.isfinite(stamp):
                raise CdrError("TFMessage stamp is not finite")
            out.append(Transform2D(str(tf.header.frame_id), str(tf.child_frame_id),
                                   Pose2D(float(tr.x), float(tr.y), yaw), stamp))
        return out

    def encode_tf(self, transforms: list[Transform2D]) -> bytes:
        t = self._t
        items = []
        for tf in transforms:
            pose = self._pose_msg(tf.pose)
            items.append(t["geometry_msgs/msg/TransformStamped"](
                header=self._header(tf.stamp_s, tf.parent),
                child_frame_id=tf.child,
                transform=t["geometry_msgs/msg/Transform"](
                    translation=self._vector3(tf.pose.x_m, tf.pose.y_m, 0.0), rotation=pose.orientation,
                ),
            ))
        return self._encode(t[TF_MESSAGE](transforms=items), TF_MESSAGE)

    # -- Path, goal and dynamic areas (mada -> RViz) ------------------------------------------
    def encode_path(self, points_xy: np.ndarray, stamp_s: float, *, frame_id: str = "map") -> bytes:
        """nav_msgs/Path of the waypoints; each pose heads towards the next one (the last keeps
        the heading of the segment before it)."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        d = np.diff(pts, axis=0)
        yaw = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
        yaw = np.append(yaw, yaw[-1] if len(yaw) else 0.0)[: len(pts)]
        header = self._header(max(stamp_s, 0.0), frame_id)
        poses = [
            self._t[POSE_STAMPED](header=header, pose=self._pose_msg(Pose2D(float(x), float(y), float(a))))
            for (x, y), a in zip(pts, yaw, strict=True)
        ]
        return self._encode(self._t[PATH](header=header, poses=poses), PATH)

    def decode_path(self, data: bytes) -> StampedPath:
        msg = self._decode(data, PATH)
        poses = np.array([[p.pose.position.x, p.pose.position.y,
                           yaw_from_quaternion(p.pose.orientation.x, p.pose.orientation.y,
                                               p.pose.orientation.z, p.pose.orientation.w)]
                          for p in msg.poses], dtype=np.float64).reshape(-1, 3)
        return StampedPath(str(msg.header.frame_id), _stamp_s(msg.header), poses)

    def encode_pose_stamped(self, pose: Pose2D, stamp_s: float, *, frame_id: str = "map") -> bytes:
        header = self._header(max(stamp_s, 0.0), frame_id)
        msg = self._t[POSE_STAMPED](header=header, pose=self._pose_msg(pose))
        return self._encode(msg, POSE_STAMPED)

    def decode_pose_stamped(self, data: bytes) -> tuple[Pose2D, float, str]:
        msg = self._decode(data, POSE_STAMPED)
        return self._pose2d(msg.pose, "PoseStamped pose"), _stamp_s(msg.header), str(msg.header.frame_id)

    def encode_area_markers(self, polygons: list[np.ndarray], dense: np.ndarray, stamp_s: float, *,
                            frame_id: str = "map", ns: str = "mada_dynamic_areas",
                            line_width_m: float = 0.05) -> bytes:
        """visualization_msgs/MarkerArray: DELETEALL, then one closed LINE_STRIP per area."""
        t = self._t
        header = self._header(max(stamp_s, 0.0), frame_id)
        clear = self._zero(MARKER)
        clear.header, clear.ns, clear.action = header, ns, 3  # DELETEALL
        markers = [clear]
        for i, (ring, is_dense) in enumerate(zip(polygons, np.asarray(dense, dtype=bool), strict=True)):
            ring = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
            if len(ring) and not np.array_equal(ring[0], ring[-1]):
                ring = np.vstack([ring, ring[:1]])
            mk = self._zero(MARKER)
            mk.header, mk.ns, mk.id, mk.type, mk.action = header, ns, i, 4, 0  # LINE_STRIP, ADD
            mk.pose = self._pose_msg(Pose2D(0.0, 0.0, 0.0))
            mk.scale = self._vector3(line_width_m, 0.0, 0.0)
            r, g, b, a = DENSE_RGBA if is_dense else SPARSE_RGBA
            mk.color = t["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=a)
            mk.points = [t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0) for x, y in ring]
            markers.append(mk)
        return self._encode(t[MARKER_ARRAY](markers=markers), MARKER_ARRAY)

    def decode_marker_array(self, data: bytes) -> list[AreaMarker]:
        msg = self._decode(data, MARKER_ARRAY)
        out = []
        for mk in msg.markers:
            pts = np.array([[p.x, p.y] for p in mk.points], dtype=np.float64).reshape(-1, 2)
            rgba = (float(mk.color.r), float(mk.color.g), float(mk.color.b), float(mk.color.a))
            out.append(AreaMarker(str(mk.ns), int(mk.id), int(mk.type), int(mk.action),
                                  str(mk.header.frame_id), _stamp_s(mk.header), pts, rgba))
        return out

    # -- OccupancyGrid ------------------------------------------------------------------------
    def decode_occupancy_grid(self, data: bytes, *, name: str = "map",
                              occupied_thresh: float = 0.65, free_thresh: float = 0.25) -> GridMap:
        msg = self._decode(data, OCCUPANCY_GRID)
        info = msg.info
        # resolution is float32 on the wire: take its shortest decimal (0.05, not 0.0500000007)
        h, w, res = int(info.height), int(info.width), float(str(np.float32(info.resolution)))
        values = np.asarray(msg.data)
        if h * w > MAX_GRID_CELLS:
            raise CdrError(f"OccupancyGrid of {w} x {h} cells is too large")
        if values.size != h * w:
            raise CdrError(f"OccupancyGrid data has {values.size} cells, expected width x height = {w} x {h}")
        if not (math.isfinite(res) and res > 0):
            raise CdrError(f"OccupancyGrid resolution must be positive, got {res}")
        origin = self._pose2d(info.origin, "OccupancyGrid origin")
        try:
            return grid_from_occupancy(
                values.astype(np.int64).reshape(h, w),
                resolution_m=res,
                origin_xy_m=(origin.x_m, origin.y_m),
                origin_yaw_rad=origin.yaw_rad,
                name=name,
                occupied_thresh=occupied_thresh,
                free_thresh=free_thresh,
            )
        except UserInputError as exc:
            raise CdrError(f"OccupancyGrid cannot be used: {exc}") from None

    def encode_occupancy_grid(self, grid: GridMap, stamp_s: float = 0.0, *, frame_id: str = "map") -> bytes:
        """free 0, occupied 100, unknown -1; row-major with row 0 at the origin (lowest y)."""
        t = self._t
        values = np.full(grid.shape, -1, dtype=np.int8)
        values[grid.free] = 0
        values[grid.occupied] = 100
        h, w = grid.shape
        info = t["nav_msgs/msg/MapMetaData"](
            map_load_time=self._header(stamp_s, frame_id).stamp,
            resolution=float(grid.resolution_m),
            width=int(w),
            height=int(h),
            origin=self._pose_msg(Pose2D(*grid.origin_xy_m, grid.origin_yaw_rad)),
        )
        msg = t[OCCUPANCY_GRID](header=self._header(stamp_s, frame_id), info=info, data=values.ravel())
        return self._encode(msg, OCCUPANCY_GRID)
