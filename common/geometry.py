"""Small geometry helpers: 2-D poses, angle wrapping, rigid transforms."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_angle_rad(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (or array of angles) to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Pose2D:
    """A planar pose in the world (map) frame: metres and radians."""

    x_m: float
    y_m: float
    yaw_rad: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m], dtype=np.float64)

    def compose(self, other: Pose2D) -> Pose2D:
        """self * other: `other` expressed in this pose's frame, returned in the world frame."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return Pose2D(
            self.x_m + c * other.x_m - s * other.y_m,
            self.y_m + s * other.x_m + c * other.y_m,
            float(wrap_angle_rad(self.yaw_rad + other.yaw_rad)),
        )

    def distance_to_m(self, other: Pose2D) -> float:
        return math.hypot(self.x_m - other.x_m, self.y_m - other.y_m)
