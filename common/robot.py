"""The robot: a Turtlebot-like differential-drive disc.

Defaults follow a Kobuki/Turtlebot 2 base (radius ~0.18 m, 0.7 m/s top speed)
rounded for safety margins: radius 0.2 m, v_max 0.5 m/s, omega_max 1.5 rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.errors import ConfigError


@dataclass(frozen=True)
class RobotConfig:
    radius_m: float = 0.2  # footprint radius R (disc)
    v_max_mps: float = 0.5  # maximum forward speed
    w_max_rps: float = 1.5  # maximum turn rate, rad/s
    accel_mps2: float = 1.0  # linear acceleration limit
    brake_mps2: float = 2.0  # linear deceleration limit (braking)
    alpha_rps2: float = 3.0  # angular acceleration limit, rad/s^2

    def __post_init__(self) -> None:
        for name in ("radius_m", "v_max_mps", "w_max_rps", "accel_mps2", "brake_mps2", "alpha_rps2"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"robot.{name} must be a positive number, got {value!r}")
