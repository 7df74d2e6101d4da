"""The simulated world's parameters (the truth side, paper Sec. 8.1.2): `SimConfig` and the reactive
crowd's `SocialForceConfig`.

They sit outside `common.sim` because they are part of the mission configuration every process
reads (`common.mission.config`), and the planning side never imports the simulator. The simulator
reads them from here (`common.sim.config`, `common.sim.social_force` re-export them).

`SimConfig`'s defaults reproduce the paper's simulation set-up: a 360 deg laser, people as
0.5 x 0.35 m rectangles, the four movement patterns with their time intervals (standing still
5-15 s, straight 5-20 s, turning left / right 1-3 s, equally likely), and a check of every
manoeuvre against the static map one step ahead. `SocialForceConfig` is the social force model of
`common.sim.social_force` (``--crowd reactive``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.errors import ConfigError

CROWDS = ("paper", "reactive")  # the people's behaviour: the paper's manoeuvres (Sec. 8.1.2) or social forces
OBSTACLE_SPEEDS = ("slow", "fast")  # the people's speed: v_r/3, w_r/2 or v_r, w_r (Sec. 8.1.2)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _positive(name: str, value: object) -> None:
    if not (_is_number(value) and value > 0):  # type: ignore[operator]
        raise ConfigError(f"sim.{name} must be a positive number, got {value!r}")


def _interval(name: str, value: object) -> None:
    ok = isinstance(value, tuple) and len(value) == 2 and all(_is_number(v) for v in value)
    if not ok or not (0 < value[0] <= value[1]):  # type: ignore[index]
        raise ConfigError(f"sim.{name} must be a (min, max) pair of seconds, 0 < min <= max, got {value!r}")


@dataclass(frozen=True)
class SimConfig:
    dt_s: float = 0.1  # simulation step, seconds
    laser_beams: int = 720  # beams per sweep
    laser_angle_min_rad: float = -math.pi  # angle of beam 0 in the laser frame, rad
    laser_fov_rad: float = 2.0 * math.pi  # angular span of the sweep (increment = fov / beams), rad
    laser_range_max_m: float = 30.0  # beyond this a beam reports "no return" (inf), metres
    laser_range_min_m: float = 0.05  # readings below this are invalid (LaserScan semantics), metres
    person_length_m: float = 0.5  # person rectangle side along its heading, metres
    person_width_m: float = 0.35  # person rectangle side across its heading, metres
    person_margin_m: float = 0.0  # clearance beyond its half diagonal a person keeps from walls, metres
    still_s: tuple[float, float] = (5.0, 15.0)  # duration range of "stand still", seconds
    straight_s: tuple[float, float] = (5.0, 20.0)  # duration range of "move straight", seconds
    turn_left_s: tuple[float, float] = (1.0, 3.0)  # duration range of "turn left", seconds
    turn_right_s: tuple[float, float] = (1.0, 3.0)  # duration range of "turn right", seconds
    region_escape_prob: float = 0.1  # probability a region-leaving manoeuvre is accepted (unitless)
    max_redraws: int = 10  # redraws of a rejected manoeuvre before standing still this step (count)
    min_start_distance_m: float = 1.5  # people start at least this far from the robot start, metres

    def __post_init__(self) -> None:
        for name in ("dt_s", "laser_range_max_m", "laser_range_min_m", "person_length_m", "person_width_m",
                     "laser_fov_rad"):
            _positive(name, getattr(self, name))
        if self.laser_fov_rad > 2.0 * math.pi + 1e-9:
            raise ConfigError(f"sim.laser_fov_rad must be at most 2*pi, got {self.laser_fov_rad!r}")
        if not _is_number(self.laser_angle_min_rad):
            raise ConfigError(f"sim.laser_angle_min_rad must be finite, got {self.laser_angle_min_rad!r}")
        if self.laser_range_min_m >= self.laser_range_max_m:
            raise ConfigError("sim.laser_range_min_m must be smaller than sim.laser_range_max_m")
        if not (_is_count(self.laser_beams) and self.laser_beams >= 1):
            raise ConfigError(f"sim.laser_beams must be a positive integer, got {self.laser_beams!r}")
        for name in ("still_s", "straight_s", "turn_left_s", "turn_right_s"):
            value = getattr(self, name)
            if isinstance(value, list):  # a TOML array
                value = tuple(value)
                object.__setattr__(self, name, value)
            _interval(name, value)
        p = self.region_escape_prob
        if not (_is_number(p) and 0.0 <= p <= 1.0):
            raise ConfigError(f"sim.region_escape_prob must be a probability in [0, 1], got {p!r}")
        if not (_is_count(self.max_redraws) and self.max_redraws >= 0):
            raise ConfigError(f"sim.max_redraws must be a non-negative integer, got {self.max_redraws!r}")
        m = self.person_margin_m
        if not (_is_number(m) and m >= 0):
            raise ConfigError(f"sim.person_margin_m must be a non-negative number, got {m!r}")
        d = self.min_start_distance_m
        if not (_is_number(d) and d >= 0):
            raise ConfigError(f"sim.min_start_distance_m must be a non-negative number, got {d!r}")

    @property
    def laser_increment_rad(self) -> float:
        """Angle between consecutive beams."""
        return self.laser_fov_rad / self.laser_beams


@dataclass(frozen=True)
class SocialForceConfig:
    tau_s: float = 0.5  # relaxation time towards the desired velocity, seconds
    people_a_mps2: float = 2.0  # strength of the repulsion between people, m/s^2
    people_b_m: float = 0.3  # range of the repulsion between people, metres
    robot_a_mps2: float = 4.0  # strength of the repulsion from the robot (when seen), m/s^2
    robot_b_m: float = 0.5  # range of the repulsion from the robot, metres
    anisotropy: float = 0.35  # lambda: weight of an interaction straight behind (1 = isotropic)
    max_force_mps2: float = 10.0  # each interaction is capped at this, m/s^2
    max_speed_factor: float = 1.5  # speed cap as a multiple of the crowd's walking speed
    view_range_m: float = 8.0  # a person sees the robot up to this distance, metres
    fov_rad: float = math.radians(200.0)  # a person's field of view, centred on the heading, rad
    memory_s: float = 2.0  # the robot is avoided this long after it was last seen, seconds
    person_radius_m: float = 0.3  # the radius a person counts with in the forces, metres

    def __post_init__(self) -> None:
        for name in ("tau_s", "people_b_m", "robot_b_m", "max_force_mps2", "max_speed_factor",
                     "view_range_m", "fov_rad", "person_radius_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"social_force.{name} must be a positive number, got {v!r}")
        for name in ("people_a_mps2", "robot_a_mps2", "memory_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"social_force.{name} must be a number >= 0, got {v!r}")
        if not (0.0 <= self.anisotropy <= 1.0):
            raise ConfigError(f"social_force.anisotropy must be in [0, 1], got {self.anisotropy!r}")
