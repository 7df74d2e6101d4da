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
- ``geometry_msgs/msg/Twist`` from (v, w); plus the encoders a test robot needs.

Every bad payload raises ``CdrError`` (a ``UserInputError``) with one sentence, never another
exception. Pure module: no zenoh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rosbags.typesys import Stores, get_typestore

from common.errors import UserInputError
from common.geometry import Pose2D, wrap_angle_rad
from common.grid import GridMap
from common.maps.ros_map import grid_from_occupancy
from common.scan import LaserScan

__all__ = [
    "AMCL_POSE",
    "DISTROS",
    "LASER_SCAN",
    "OCCUPANCY_GRID",
    "ODOMETRY",
    "TWIST",
    "CdrError",
    "RobotState",
    "RosTypes",
    "yaw_from_quaternion",
]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
AMCL_POSE = "geometry_msgs/msg/PoseWithCovarianceStamped"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
TWIST = "geometry_msgs/msg/Twist"
DISTROS = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}
MAX_CDR_BYTES = 10**8  # a payload larger than this is refused before parsing
MAX_SCAN_BEAMS = 100_000  # more beams than any planar lidar
MAX_GRID_CELLS = 200_000_000
_CENTRE = Pose2D(0.0, 0.0, 0.0)  # a laser at the robot centre


class CdrError(UserInputError):
    """A payload that is not a valid CDR message of the expected ROS type."""


@dataclass(frozen=True)
class RobotState:
    """A robot pose from odometry / AMCL: where, when, and how fast (if the message says)."""

    pose: Pose2D  # position and heading in the message's frame
    stamp_s: float  # header stamp, seconds
    velocity: tuple[float, float] | None  # (v m/s, w rad/s) from the twist; None without one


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
        return LaserScan(
            stamp_s=stamp,
            angle_min_rad=float(wrap_angle_rad(a0)),
            angle_increment_rad=inc,
            ranges_m=ranges,
            range_min_m=rmin,
            range_max_m=rmax,
            mount=mount,
        )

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
