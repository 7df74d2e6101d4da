"""A planar laser scan, as a robot reports it (sensor_msgs/LaserScan semantics)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import Pose2D


@dataclass(frozen=True, eq=False)
class LaserScan:
    """Ranges of one sweep. Invalid readings are ``inf`` (no return) or ``nan``.

    ``mount`` is the laser's pose in the robot frame (x forward, y left).
    """

    stamp_s: float  # time of the sweep, seconds
    angle_min_rad: float  # angle of ranges_m[0] in the laser frame
    angle_increment_rad: float  # angle between consecutive beams
    ranges_m: np.ndarray  # float32 [N]
    range_min_m: float = 0.05  # readings below this are invalid
    range_max_m: float = 30.0  # readings above this are "no return"
    mount: Pose2D = Pose2D(0.0, 0.0, 0.0)  # noqa: RUF009 (Pose2D is frozen: a shared default is safe)

    @property
    def beam_count(self) -> int:
        return int(self.ranges_m.shape[0])

    def beam_angles_rad(self) -> np.ndarray:
        """Beam angles in the laser frame."""
        return self.angle_min_rad + self.angle_increment_rad * np.arange(self.beam_count)

    def valid_mask(self) -> np.ndarray:
        """Beams with a real return: finite, within [range_min, range_max]."""
        r = self.ranges_m
        with np.errstate(invalid="ignore"):
            return np.isfinite(r) & (r >= self.range_min_m) & (r <= self.range_max_m)

    def laser_pose(self, robot_pose: Pose2D) -> Pose2D:
        """The laser's pose in the world, given the robot's."""
        return robot_pose.compose(self.mount)

    def hit_points_xy(self, robot_pose: Pose2D) -> np.ndarray:
        """World points (N, 2) of the valid returns."""
        lp = self.laser_pose(robot_pose)
        ok = self.valid_mask()
        a = self.beam_angles_rad()[ok] + lp.yaw_rad
        r = self.ranges_m[ok].astype(np.float64)
        return np.stack([lp.x_m + r * np.cos(a), lp.y_m + r * np.sin(a)], axis=1)

    def free_ranges_m(self, cap_m: float) -> np.ndarray:
        """Per beam, how far the space is known to be free, capped at ``cap_m``.

        A valid return gives its range; "no return" (inf or above range_max) means
        free up to range_max; nan or below range_min tells nothing (0).
        """
        r = self.ranges_m.astype(np.float64)
        out = np.zeros_like(r)
        ok = self.valid_mask()
        out[ok] = r[ok]
        with np.errstate(invalid="ignore"):
            no_return = np.isposinf(r) | (np.isfinite(r) & (r > self.range_max_m))
        out[no_return] = self.range_max_m
        return np.minimum(out, cap_m)

    @property
    def fov_rad(self) -> float:
        return abs(self.angle_increment_rad) * self.beam_count

    def covers_full_circle(self) -> bool:
        return self.fov_rad >= 2 * math.pi - 1e-6
