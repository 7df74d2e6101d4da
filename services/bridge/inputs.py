"""The robot's newest data in the bridge, filled from zenoh's threads.

Pose sources (``BridgeConfig.pose_source``):

- ``odom``: nav_msgs/Odometry taken as the map-frame pose (a robot started at a known place);
- ``amcl_pose``: AMCL's pose carried forward by odometry (the map <- odom correction recomputed at
  every AMCL pose from the odometry sample nearest its stamp);
- ``tf``: REP-105 transforms on ``/tf``: the odom -> base_link chain gives the odometry samples
  (velocity from consecutive samples), the map -> odom transform the correction, looked up at
  each sample's stamp (``common.ros_tf.TfTree``). slam_toolbox and most localisers publish only
  ``map -> odom``: no pose topic is needed.

``/tf_static`` goes into the same tree whatever the pose source: the laser mount is the static
``base_link -> <scan frame>`` transform when the robot publishes one.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

from common.geometry import Pose2D, wrap_angle_rad
from common.grid import GridMap
from common.ros_cdr import RobotState
from common.ros_tf import TfTree, Transform2D, frame_name, inverse
from common.scan import LaserScan


class RobotInputs:
    """Odometry history (or its TF equivalent), the map <- odom correction, scans, map, TF."""

    def __init__(self, pose_source: str, *, odom_history: int = 200, map_frame: str = "map",
                 odom_frame: str = "odom", base_frame: str = "base_link") -> None:
        self.pose_source = pose_source
        self.map_frame, self.odom_frame = frame_name(map_frame), frame_name(odom_frame)
        self.base_frame = frame_name(base_frame)
        self._cond = threading.Condition()
        self._odom: deque[RobotState] = deque(maxlen=odom_history)
        self._odom_wall_s = -math.inf
        self._correction: Pose2D | None = None  # map <- odom, from the last AMCL pose
        self._scan: LaserScan | None = None
        self._scan_frame = ""
        self._scan_seq = 0
        self._scan_taken = 0
        self._grid: GridMap | None = None
        self._tf = TfTree(history=odom_history)
        self._robot_clock: tuple[float, float] | None = None  # (robot stamp, monotonic) of the newest
        self.path_length_m = 0.0

    # -- producers (zenoh threads) --------------------------------------------------------------
    def _tick(self, stamp_s: float) -> None:
        if self._robot_clock is None or stamp_s >= self._robot_clock[0]:
            self._robot_clock = (stamp_s, time.monotonic())

    def _add_odom_locked(self, st: RobotState) -> None:
        if self._odom:
            prev = self._odom[-1].pose
            self.path_length_m += math.hypot(st.pose.x_m - prev.x_m, st.pose.y_m - prev.y_m)
        self._odom.append(st)
        self._odom_wall_s = time.monotonic()
        self._tick(st.stamp_s)
        self._cond.notify_all()

    def offer_odom(self, st: RobotState) -> None:
        with self._cond:
            self._add_odom_locked(st)

    def offer_amcl(self, st: RobotState) -> None:
        with self._cond:
            if not self._odom:
                return  # AMCL is carried forward by odometry: wait for the first odometry
            near = min(self._odom, key=lambda o: abs(o.stamp_s - st.stamp_s))
            self._correction = st.pose.compose(inverse(near.pose))
            self._cond.notify_all()

    def offer_tf(self, transforms: list[Transform2D], *, static: bool = False) -> None:
        """A TFMessage. With pose source ``tf`` a new odom -> base sample becomes an odometry sample."""
        with self._cond:
            for tf in transforms:
                self._tf.add(tf, static=static)
            self._cond.notify_all()
            if static or self.pose_source != "tf":
                return
            stamp = self._tf.newest_stamp(self.odom_frame, self.base_frame)
            if stamp is None or (self._odom and stamp <= self._odom[-1].stamp_s):
                return
            pose = self._tf.lookup(self.odom_frame, self.base_frame, stamp)
            if pose is None:
                return
            self._add_odom_locked(RobotState(pose, stamp, self._velocity(pose, stamp)))

    def _velocity(self, pose: Pose2D, stamp_s: float) -> tuple[float, float] | None:
        if not self._odom:
            return None
        prev = self._odom[-1]
        dt = stamp_s - prev.stamp_s
        if not dt > 0:
            return None
        dx, dy = pose.x_m - prev.pose.x_m, pose.y_m - prev.pose.y_m
        v = (dx * math.cos(prev.pose.yaw_rad) + dy * math.sin(prev.pose.yaw_rad)) / dt
        w = float(wrap_angle_rad(pose.yaw_rad - prev.pose.yaw_rad)) / dt
        return float(v), float(w)

    def offer_scan(self, framed: tuple[LaserScan, str]) -> None:
        scan, frame = framed
        with self._cond:
            self._scan = scan
            self._scan_frame = frame_name(frame)
            self._scan_seq += 1
            self._tick(scan.stamp_s)
            self._cond.notify_all()

    def offer_grid(self, grid: GridMap) -> None:
        with self._cond:
            if self._grid is None:
                self._grid = grid
                self._cond.notify_all()

    # -- consumers ------------------------------------------------------------------------------
    @property
    def odom_wall_s(self) -> float:
        """monotonic() of the newest pose sample (odometry, or odom -> base on /tf)."""
        with self._cond:
            return self._odom_wall_s

    def robot_now_s(self) -> float:
        """The robot's clock now: its newest stamp plus the wall time since (for TwistStamped)."""
        with self._cond:
            if self._robot_clock is None:
                return time.time()
            stamp, wall = self._robot_clock
            return stamp + (time.monotonic() - wall)

    def state_at(self, stamp_s: float | None = None) -> RobotState | None:
        """The map-frame state nearest to ``stamp_s`` (newest when None), or None if unknown yet."""
        with self._cond:
            return self._state_locked(stamp_s)

    def _state_locked(self, stamp_s: float | None) -> RobotState | None:
        if not self._odom:
            return None
        st = self._odom[-1] if stamp_s is None else min(self._odom, key=lambda o: abs(o.stamp_s - stamp_s))
        if self.pose_source == "odom":
            return st
        if self.pose_source == "tf":
            correction = self._tf.lookup(self.map_frame, self.odom_frame, st.stamp_s)
        else:
            correction = self._correction
        if correction is None:
            return None
        return RobotState(correction.compose(st.pose), st.stamp_s, st.velocity)

    def laser_mount(self) -> tuple[Pose2D, str] | None:
        """(base_link <- laser, laser frame) from /tf_static, or None (no scan or no such transform)."""
        with self._cond:
            frame = self._scan_frame
            if not frame or not self._tf.is_static_chain(self.base_frame, frame):
                return None
            pose = self._tf.lookup(self.base_frame, frame)
            return (pose, frame) if pose is not None else None

    def wait(self, predicate: Callable[[], bool], timeout_s: float, stop: threading.Event) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate():
                rem = deadline - time.monotonic()
                if rem <= 0 or stop.is_set():
                    return False
                self._cond.wait(min(rem, 0.1))
            return True

    def first_pose(self, timeout_s: float, stop: threading.Event) -> RobotState | None:
        ok = self.wait(lambda: self._state_locked(None) is not None, timeout_s, stop)
        return self.state_at() if ok else None

    def wait_laser_mount(self, timeout_s: float, stop: threading.Event) -> tuple[Pose2D, str] | None:
        """The /tf_static mount once a scan and the transform are both in, or None at the deadline."""
        def ready() -> bool:
            return bool(self._scan_frame) and self._tf.is_static_chain(self.base_frame, self._scan_frame)

        self.wait(ready, timeout_s, stop)
        return self.laser_mount()

    def grid(self, timeout_s: float, stop: threading.Event) -> GridMap | None:
        self.wait(lambda: self._grid is not None, timeout_s, stop)
        with self._cond:
            return self._grid

    def take_scan(self, timeout_s: float) -> LaserScan | None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._scan_seq == self._scan_taken:
                rem = deadline - time.monotonic()
                if rem <= 0:
                    return None
                self._cond.wait(rem)
            self._scan_taken = self._scan_seq
            return self._scan
