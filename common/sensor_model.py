"""How a real robot's laser relates to the robot and to the monitoring range (paper Sec. 8.5).

The paper's real-robot experiment (Sec. 8.5) uses a Turtlebot with a Hokuyo lidar of 20 m
range and a 180 deg field of view, while monitoring needs the robot within v_r = 5 m: the laser
range (what perception tracks obstacles with) and the monitoring range (``MissionConfig.
visibility_range_m``, what counts as observed, Sec. 5.1 / 8.1.4) are separate. This module
holds the pure helpers for that sensor: the laser mount (its pose in the robot frame, the
``mount`` of ``common.scan.LaserScan``) and the field-of-view facts of a sweep.

Invalid readings are never rewritten: ``inf`` is "no return" (free up to range_max), ``nan`` and
readings below range_min tell nothing (see ``LaserScan.free_ranges_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.errors import ConfigError
from common.geometry import Pose2D
from common.scan import LaserScan

__all__ = ["LaserMount", "invalid_counts", "scan_fov_deg"]


def _finite(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class LaserMount:
    """The laser's pose in the robot frame (x forward, y left), as the robot's URDF/TF gives it."""

    x_m: float = 0.0  # laser position ahead of the robot centre, metres
    y_m: float = 0.0  # laser position left of the robot centre, metres
    yaw_rad: float = 0.0  # laser heading relative to the robot heading, radians

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "yaw_rad"):
            if not _finite(getattr(self, name)):
                raise ConfigError(f"laser mount {name} must be a finite number, got {getattr(self, name)!r}")
        if math.hypot(self.x_m, self.y_m) > 5.0:
            raise ConfigError(
                f"laser mount offset ({self.x_m}, {self.y_m}) is more than 5 m from the robot centre"
            )

    @property
    def pose(self) -> Pose2D:
        return Pose2D(float(self.x_m), float(self.y_m), float(self.yaw_rad))


def scan_fov_deg(scan: LaserScan) -> float:
    """The angular span of the sweep, degrees (count x increment, as the perception uses it)."""
    return math.degrees(scan.fov_rad)


def invalid_counts(scan: LaserScan) -> dict[str, int]:
    """How many beams are no-return (inf / above max), NaN, and below range_min."""
    r = scan.ranges_m.astype(np.float64)
    with np.errstate(invalid="ignore"):
        return {
            "no_return": int(np.count_nonzero(np.isposinf(r) | (np.isfinite(r) & (r > scan.range_max_m)))),
            "nan": int(np.count_nonzero(np.isnan(r))),
            "below_min": int(np.count_nonzero(np.isfinite(r) & (r < scan.range_min_m))),
        }
