"""Conversions between wire messages (`common.messages`) and the library's domain types.

Every stage consumes and produces messages, so the in-process runner and the Zenoh services
feed the algorithms exactly the same values (the codec round-trips bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common import messages as m
from common.geometry import Pose2D
from common.scan import LaserScan


def pose_of(msg: m.Pose) -> Pose2D:
    return Pose2D(msg.x_m, msg.y_m, msg.yaw_rad)


def scan_of(msg: m.Scan) -> LaserScan:
    return LaserScan(
        stamp_s=msg.stamp_s,
        angle_min_rad=msg.angle_min_rad,
        angle_increment_rad=msg.angle_increment_rad,
        ranges_m=msg.ranges_m,
        range_min_m=msg.range_min_m,
        range_max_m=msg.range_max_m,
        mount=Pose2D(msg.mount_x_m, msg.mount_y_m, msg.mount_yaw_rad),
    )


def scan_pose_of(msg: m.Scan) -> Pose2D:
    """The robot pose (map frame) the sweep was taken from."""
    return Pose2D(msg.robot_x_m, msg.robot_y_m, msg.robot_yaw_rad)


def scan_msg(scan: LaserScan, *, step: int, robot: Pose2D) -> m.Scan:
    """The wire scan of ``scan``, taken with the robot at ``robot`` (map frame)."""
    return m.Scan(
        stamp_s=float(scan.stamp_s),
        step=int(step),
        angle_min_rad=float(scan.angle_min_rad),
        angle_increment_rad=float(scan.angle_increment_rad),
        range_min_m=float(scan.range_min_m),
        range_max_m=float(scan.range_max_m),
        ranges_m=np.ascontiguousarray(scan.ranges_m, dtype=np.float32),
        mount_x_m=float(scan.mount.x_m),
        mount_y_m=float(scan.mount.y_m),
        mount_yaw_rad=float(scan.mount.yaw_rad),
        robot_x_m=float(robot.x_m),
        robot_y_m=float(robot.y_m),
        robot_yaw_rad=float(robot.yaw_rad),
    )


def pose_msg(pose: Pose2D, velocity: tuple[float, float], *, stamp_s: float, step: int) -> m.Pose:
    return m.Pose(
        stamp_s=float(stamp_s),
        step=int(step),
        x_m=float(pose.x_m),
        y_m=float(pose.y_m),
        yaw_rad=float(pose.yaw_rad),
        v_mps=float(velocity[0]),
        w_rps=float(velocity[1]),
    )


@dataclass(frozen=True, eq=False)
class AreaView:
    """What the planner needs of a dynamic area (the velocity map of eq. 6)."""

    area_id: int
    cells_rc: np.ndarray  # int32 [K, 2] planning cells (area buffered by the safety margin)
    n_obstacles: int  # obstacles currently inside
    density: float  # n_do / |A|
    dense: bool  # density > O_th


def area_views(msg: m.DynamicAreas) -> tuple[AreaView, ...]:
    return tuple(
        AreaView(int(i), cells, int(n), float(rho), bool(dense))
        for i, cells, n, rho, dense in zip(
            msg.area_ids, msg.cells, msg.n_obstacles, msg.density, msg.dense, strict=True
        )
    )


def visible_obstacles(msg: m.Obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Positions (K, 2) and radii (K,) of the tracked obstacles seen in this scan (x_do)."""
    keep = np.asarray(msg.visible, dtype=bool)
    return msg.positions_xy[keep], msg.radii_m[keep]
