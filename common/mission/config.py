"""Mission configuration: one frozen dataclass, built from CLI options or JSON.

Defaults follow the paper's recommended set (Sec. 8.5): O_th = 10 %, safety distance 1.5 R,
memory mode (ii) "forget_empty_areas".
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field

from common.defaults import MEMORY_MODE, MEMORY_MODES, O_TH, SAFETY_FACTOR
from common.errors import ConfigError
from common.robot import RobotConfig

OBSTACLE_SPEEDS = ("slow", "fast")
CROWDS = ("paper", "reactive")  # the people's behaviour: the paper's (Sec. 8.1.2) or social forces


@dataclass(frozen=True)
class MissionConfig:
    map: str = "small"  # built-in scenario name, a scenario .toml or a map .yaml
    strategy: str = "mada"  # planning strategy name (registry in common.planning.strategies)
    follower: str = "paper"  # follower name (registry in common.follower)
    obstacles: int | None = None  # number of people; None = the scenario's non-dense preset
    obstacle_speed: str = "slow"  # "slow" (v_r/3, w_r/2) or "fast" (v_r, w_r), Sec. 8.1.2
    seed: int = 0  # seeds the simulator (people, placement); the planner is deterministic
    max_time_s: float = 600.0  # mission time limit, simulated seconds
    dt_s: float = 0.1  # control / simulation period, seconds
    replan_period_s: float = 0.5  # steady low-level replanning period, seconds (Sec. 7.2)
    o_th: float = O_TH  # occupancy threshold O_th as a fraction (Sec. 7.2.2)
    safety_factor: float = SAFETY_FACTOR  # safety distance as a multiple of the robot radius (Sec. 8.2.3)
    memory_mode: str = MEMORY_MODE  # area memory mode (Sec. 8.2.4)
    projection_s: float = 0.0  # horizon of obstacle motion projection, seconds (Sec. 8.3.1); 0 = off
    visibility_range_m: float | None = None  # monitoring range r_v; None = the scenario's
    start: tuple[float, float, float] | None = None  # robot start (x, y, yaw); None = the scenario's
    fmm_window_m: float = 5.0  # path wavefront limited to the start-goal box grown by this, metres; 0 = map
    fmm_corridor: bool = False  # fresh fronts on big windows run in a coarse corridor first (fmm_path)
    # everything left cut off and no dense area to watch: end after this, s (> the 30 s out-of-sight horizon)
    blocked_wait_s: float = 40.0
    stuck_window_s: float = 60.0  # no progress (motion or new cells) for this long = stuck, seconds
    safety_layer: bool = True  # people-aware safety layer after the follower (follower/people_safety.py)
    crowd: str = "paper"  # the people: "paper" (random manoeuvres, Sec. 8.1.2) or "reactive" (social forces)
    attentiveness: float = 1.0  # reactive crowd: share of people who avoid the robot once they see it
    robot: RobotConfig = field(default_factory=RobotConfig)  # robot footprint and limits

    def __post_init__(self) -> None:
        if not isinstance(self.map, str) or not self.map:
            raise ConfigError("map must be a scenario name or a file path")
        for name in ("strategy", "follower"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ConfigError(f"{name} must be a non-empty name, got {getattr(self, name)!r}")
        if not isinstance(self.robot, RobotConfig):
            raise ConfigError(f"robot must be a RobotConfig, got {self.robot!r}")
        if self.obstacles is not None and (
            not isinstance(self.obstacles, int) or isinstance(self.obstacles, bool) or self.obstacles < 0
        ):
            raise ConfigError(f"obstacles must be a non-negative integer, got {self.obstacles!r}")
        if self.obstacle_speed not in OBSTACLE_SPEEDS:
            raise ConfigError(
                f"obstacle speed must be one of {', '.join(OBSTACLE_SPEEDS)}, got {self.obstacle_speed!r}"
            )
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {self.seed!r}")
        for name in ("max_time_s", "dt_s", "replan_period_s", "blocked_wait_s", "stuck_window_s"):
            value = getattr(self, name)
            if not _positive(value):
                raise ConfigError(f"{name.replace('_', '-')} must be a positive number, got {value!r}")
        if not (_finite(self.fmm_window_m) and self.fmm_window_m >= 0.0):
            raise ConfigError(f"fmm-window must be >= 0 metres, got {self.fmm_window_m!r}")
        if not isinstance(self.fmm_corridor, bool):
            raise ConfigError(f"fmm-corridor must be true or false, got {self.fmm_corridor!r}")
        if not (_finite(self.o_th) and 0.0 <= self.o_th <= 1.0):
            raise ConfigError(f"o-th must be a fraction in [0, 1], got {self.o_th!r}")
        if not (_finite(self.safety_factor) and self.safety_factor >= 0.0):
            raise ConfigError(f"safety-factor must be >= 0, got {self.safety_factor!r}")
        if self.memory_mode not in MEMORY_MODES:
            raise ConfigError(
                f"memory mode must be one of {', '.join(MEMORY_MODES)}, got {self.memory_mode!r}"
            )
        if not (_finite(self.projection_s) and self.projection_s >= 0.0):
            raise ConfigError(f"projection must be >= 0 seconds, got {self.projection_s!r}")
        if not isinstance(self.safety_layer, bool):
            raise ConfigError(
                f"safety_layer must be true or false (command line: on / off), got {self.safety_layer!r}"
            )
        if self.crowd not in CROWDS:
            raise ConfigError(f"crowd must be one of {', '.join(CROWDS)}, got {self.crowd!r}")
        if not (_finite(self.attentiveness) and 0.0 <= self.attentiveness <= 1.0):
            raise ConfigError(f"attentiveness must be a fraction in [0, 1], got {self.attentiveness!r}")
        if self.visibility_range_m is not None and not _positive(self.visibility_range_m):
            raise ConfigError(f"visibility range must be a positive number, got {self.visibility_range_m!r}")
        if self.start is not None and not (
            isinstance(self.start, tuple) and len(self.start) == 3 and all(_finite(v) for v in self.start)
        ):
            raise ConfigError(f"start must be three finite numbers x, y, yaw, got {self.start!r}")

    # -- (de)serialisation: the mission config travels as JSON to every service ---------------
    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> MissionConfig:
        try:
            data = json.loads(text)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"mission config is not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError("mission config JSON must be an object")
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: dict) -> MissionConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown mission config field(s): {', '.join(unknown)}")
        data = dict(data)
        if isinstance(data.get("robot"), dict):
            try:
                data["robot"] = RobotConfig(**data["robot"])
            except TypeError as exc:
                raise ConfigError(f"robot config: {exc}") from None
        if isinstance(data.get("start"), list):
            data["start"] = tuple(data["start"])
        try:
            return cls(**data)
        except TypeError as exc:
            raise ConfigError(f"mission config: {exc}") from None


def _finite(value: object) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float (JSON can carry one)
        return False


def _positive(value: object) -> bool:
    return _finite(value) and value > 0  # type: ignore[operator]
