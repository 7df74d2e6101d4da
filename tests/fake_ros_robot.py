"""A fake ROS 2 robot as zenoh-bridge-ros2dds would show it, for the bridge tests.

A thread with its own zenoh session simulates a unicycle in a static map at a fixed rate,
ray-casts a LaserScan from a laser mounted off-centre (180 deg, with NaN and below-min readings),
and publishes CDR LaserScan / Odometry (odom frame = map frame) on ``[prefix/]scan`` and
``[prefix/]odom``; optionally the OccupancyGrid on ``[prefix/]map`` (cached for late joiners, as
a transient-local map_server). It moves by the Twists it receives on ``[prefix/]cmd_vel`` and
records them with their wall-clock times; it checks its own collisions with the walls.

Variants of today's ROS 2 robots:
- ``stamped=True``: it obeys only geometry_msgs/TwistStamped (Jazzy's diff_drive_controller and
  Nav2 default); a plain Twist does not decode and is ignored;
- ``localisation="tf"``: no odometry topic; ``/tf`` carries ``odom -> base_link`` (odometry from
  the start) and ``map -> odom`` (the start, as a localiser's correction), REP-105;
- ``tf_static=True``: ``base_link -> laser`` (its mount) on ``/tf_static``, cached (latched);
- it records what the bridge publishes back for RViz: nav_msgs/Path, the goal PoseStamped and
  the dynamic areas' MarkerArray, decoded.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh
import zenoh.ext

from common.geometry import Pose2D, wrap_angle_rad
from common.grid import GridMap
from common.ros_cdr import RosTypes
from common.ros_tf import Transform2D, inverse
from common.scan import LaserScan
from common.sim.collision import BlockedField, disc_hits_blocked
from common.sim.config import SimConfig
from common.sim.laser import LaserModel
from services.runtime import ZenohConfig, open_session

MOUNT = Pose2D(0.1, 0.05, 0.0)  # the laser 10 cm ahead and 5 cm left of the centre


def room_grid(resolution_m: float = 0.1) -> GridMap:
    """A 10 x 8 m room (walls one cell thick) with an inner wall x = 5 m from y = 0 to 5 m."""
    w, h = round(10.0 / resolution_m), round(8.0 / resolution_m)
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = True
    occ[:, 0] = occ[:, -1] = True
    c = round(5.0 / resolution_m)
    occ[: round(5.0 / resolution_m), c : c + 2] = True
    return GridMap("room", ~occ, occ, resolution_m)


@dataclass
class Twist:
    wall_s: float  # time.monotonic() at arrival
    v_mps: float
    w_rps: float
    frame_id: str = ""  # TwistStamped header (stamped robots)
    stamp_s: float | None = None  # TwistStamped stamp (stamped robots)
    robot_clock_s: float = 0.0  # the robot's clock when it arrived

    @property
    def zero(self) -> bool:
        return self.v_mps == 0.0 and self.w_rps == 0.0


class FakeRosRobot:
    def __init__(self, endpoint: str, *, grid: GridMap, start: Pose2D, prefix: str = "",
                 rate_hz: float = 20.0, mount: Pose2D = MOUNT, radius_m: float = 0.2,
                 range_max_m: float = 20.0, publish_map: bool = False, distro: str = "humble",
                 stamped: bool = False, localisation: str = "odom", tf_static: bool = False) -> None:
        self.endpoint = endpoint
        self.grid = grid
        self.prefix = prefix
        self.rate_hz = rate_hz
        self.mount = mount
        self.radius_m = radius_m
        self.publish_map = publish_map
        self.stamped = stamped
        self.localisation = localisation
        self.tf_static = tf_static
        self.start = start
        self.stamp_now = 0.0  # the robot clock of the last tick
        self.rviz: dict[str, list] = {"mada_path": [], "mada_goal": [], "mada_dynamic_areas": []}
        self.rt = RosTypes(distro)
        self.field = BlockedField.from_grid(grid)
        self.laser = LaserModel(self.field, SimConfig(
            laser_beams=181, laser_angle_min_rad=-math.pi / 2, laser_fov_rad=math.pi,
            laser_range_max_m=range_max_m, laser_range_min_m=0.05,
        ))
        self._lock = threading.Lock()
        self._pose = start
        self._cmd = (0.0, 0.0)
        self.twists: list[Twist] = []
        self.collisions = 0
        self.odom_enabled = threading.Event()
        self.odom_enabled.set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self.error: BaseException | None = None

    def key(self, topic: str) -> str:
        return f"{self.prefix}/{topic}" if self.prefix else topic

    # -- lifecycle --------------------------------------------------------------------------
    def __enter__(self) -> FakeRosRobot:
        self._thread = threading.Thread(target=self._run, name="fake-ros-robot", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError(f"fake robot did not start: {self.error}")
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    @property
    def pose(self) -> Pose2D:
        with self._lock:
            return self._pose

    def twists_copy(self) -> list[Twist]:
        with self._lock:
            return list(self.twists)

    def wait_for_twist(self, predicate, *, after_s: float, timeout_s: float) -> Twist | None:
        """The first Twist received after ``after_s`` (monotonic) satisfying ``predicate``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t in self.twists_copy():
                if t.wall_s >= after_s and predicate(t):
                    return t
            self._stop.wait(0.01)  # polling a recorded list, not a synchronisation sleep
        return None

    # -- the robot --------------------------------------------------------------------------
    def _on_twist(self, sample: zenoh.Sample) -> None:
        frame, stamp = "", None
        try:
            if self.stamped:
                v, w, stamp, frame = self.rt.decode_twist_stamped(sample.payload.to_bytes())
            else:
                v, w = self.rt.decode_twist(sample.payload.to_bytes())
        except Exception:
            return  # not the message type this controller subscribes to
        with self._lock:
            self.twists.append(Twist(time.monotonic(), v, w, frame, stamp, self.stamp_now))
            self._cmd = (v, w)

    def _on_rviz(self, topic: str, decode):
        def callback(sample: zenoh.Sample) -> None:
            try:
                value = decode(sample.payload.to_bytes())
            except Exception as exc:
                value = exc  # kept: a test fails on it
            with self._lock:
                self.rviz[topic].append(value)

        return callback

    def rviz_copy(self, topic: str) -> list:
        with self._lock:
            return list(self.rviz[topic])

    def wait_for_rviz(self, topic: str, predicate, *, timeout_s: float):
        """The first decoded message on ``topic`` satisfying ``predicate`` (None at the deadline)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for value in self.rviz_copy(topic):
                if isinstance(value, Exception):
                    raise AssertionError(f"{topic} did not decode: {value}")
                if predicate(value):
                    return value
            self._stop.wait(0.01)  # polling a recorded list, not a synchronisation sleep
        return None

    def _scan(self, pose: Pose2D, stamp_s: float) -> LaserScan:
        lp = pose.compose(self.mount)
        r = self.laser.ranges_m(lp, np.zeros((0, 5))).astype(np.float32)
        r[::17] = np.nan  # dropouts: tell nothing
        r[5::23] = 0.01  # below range_min: tell nothing
        return LaserScan(stamp_s, -math.pi / 2, math.pi / 181, r, 0.05, self.laser.cfg.laser_range_max_m,
                         self.mount)

    def _run(self) -> None:
        try:
            session = open_session(ZenohConfig(mode="peer", connect=(self.endpoint,)))
        except BaseException as exc:
            self.error = exc
            return
        try:
            subs = [session.declare_subscriber(self.key("cmd_vel"), self._on_twist)]
            decoders = {"mada_path": self.rt.decode_path, "mada_goal": self.rt.decode_pose_stamped,
                        "mada_dynamic_areas": self.rt.decode_marker_array}
            subs += [session.declare_subscriber(self.key(t), self._on_rviz(t, d))
                     for t, d in decoders.items()]
            pub_scan = session.declare_publisher(self.key("scan"))
            pub_odom = session.declare_publisher(self.key("odom"))
            pub_tf = session.declare_publisher(self.key("tf"))
            if self.tf_static:
                pub_static = zenoh.ext.declare_advanced_publisher(
                    session, self.key("tf_static"), cache=zenoh.ext.CacheConfig(1), publisher_detection=True
                )
                pub_static.put(self.rt.encode_tf([Transform2D("base_link", "laser", self.mount, 0.0)]))
            if self.publish_map:
                pub_map = zenoh.ext.declare_advanced_publisher(
                    session, self.key("map"), cache=zenoh.ext.CacheConfig(1), publisher_detection=True
                )
                pub_map.put(self.rt.encode_occupancy_grid(self.grid))
            self._ready.set()
            dt = 1.0 / self.rate_hz
            t0 = time.monotonic()
            tick = 0
            while not self._stop.is_set():
                tick += 1
                with self._lock:
                    v, w = self._cmd
                    p = self._pose
                    yaw = p.yaw_rad + w * dt
                    nxt = Pose2D(p.x_m + v * dt * math.cos(p.yaw_rad + 0.5 * w * dt),
                                 p.y_m + v * dt * math.sin(p.yaw_rad + 0.5 * w * dt),
                                 float(wrap_angle_rad(yaw)))
                    if disc_hits_blocked(self.field, nxt.xy.reshape(1, 2), self.radius_m):
                        self.collisions += 1
                        nxt = Pose2D(p.x_m, p.y_m, nxt.yaw_rad)  # the wall stops it
                    self._pose = nxt
                stamp = 1000.0 + tick * dt  # the robot's own clock
                self.stamp_now = stamp
                if self.odom_enabled.is_set():
                    if self.localisation == "tf":  # odom starts at the start pose; map -> odom = start
                        pub_tf.put(self.rt.encode_tf([
                            Transform2D("map", "odom", self.start, stamp),
                            Transform2D("odom", "base_link", inverse(self.start).compose(nxt), stamp),
                        ]))
                    else:
                        pub_odom.put(self.rt.encode_odometry(nxt, stamp, v, w))
                pub_scan.put(self.rt.encode_scan(self._scan(nxt, stamp)))
                # fixed-rate loop of the simulated robot (not a test synchronisation)
                self._stop.wait(max(0.0, t0 + tick * dt - time.monotonic()))
            for sub in subs:
                sub.undeclare()
        except BaseException as exc:
            self.error = exc
        finally:
            session.close()
