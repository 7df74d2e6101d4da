"""Mission configuration: the mission's own fields and one section per component, each section the
component's own frozen config (nested frozen dataclasses), built from CLI options, TOML or JSON.

- The mission's own fields (`map`, `strategy`, `seed`, `max_time_s`, ...) and the paper's method
  parameters that several components share (O_th, the safety distance, the memory mode, the
  projection: Sec. 8.5's recommended set, `common.defaults`) are fields of `MissionConfig` itself.
- Every other parameter belongs to one component and is a field of that component's config: the
  robot (`robot`), the followers (`paper_follower`, `dwa_follower`), the people-aware safety layer
  (`people_safety`), perception (`detection`, `tracking`, `areas`), the high-level planner
  (`high_level`), the strategy (`planning`) and the simulated world (`sim`, `social_force`).
- A component field the mission sets from one of its own (``BINDINGS``: ``areas.o_th`` is ``o_th``,
  ``areas.margin_m`` is ``safety_factor`` x ``robot.radius_m``, ...) is filled in here, once; it is
  no option, no sweep key and not in the JSON (a value given for it is refused).

Every field has one flat key: its name for a mission field, ``section.field`` in a section
(``paper_follower.turn_gain``). The CLI options and the sweep keys are derived from those fields
(`common.mission.config_keys`), so a field added to a component config is an option and a sweep
key with its default, written once, in the component.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from common.defaults import MEMORY_MODE, MEMORY_MODES, O_TH, SAFETY_FACTOR
from common.errors import ConfigError
from common.follower import FOLLOWERS
from common.follower.dwa import DwaConfig
from common.follower.paper import PaperFollowerConfig
from common.follower.people_safety import SafetyLayerConfig
from common.perception.detection import DetectionConfig
from common.perception.dynamic_areas import DynamicAreaConfig
from common.perception.tracking import TrackerConfig
from common.planning.goals import HighLevelConfig
from common.planning.strategies import STRATEGIES, StrategyConfig
from common.robot import RobotConfig
from common.world_config import CROWDS, OBSTACLE_SPEEDS, SimConfig, SocialForceConfig

__all__ = ["BINDINGS", "CROWDS", "MEMORY_MODES", "OBSTACLE_SPEEDS", "SECTIONS", "MissionConfig", "bound_keys",
           "flatten"]


def _cli(default: Any, **meta: Any) -> Any:
    """A mission field with how its option reads (``option``: its legacy name, ``help``, ``choices``,
    ``metavar``, ``flag``: a store-true switch, ``parse``: "pose" for X,Y[,YAW])."""
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class MissionConfig:
    map: str = _cli("small", help="small | large | PATH.toml (scenario, see docs/scenarios.md) | "
                    "PATH.yaml (ROS map)")  # built-in scenario name, a scenario .toml or a map .yaml
    strategy: str = _cli(
        "mada", choices=tuple(STRATEGIES),
        help="planning strategy: mada (the paper's method), madp (MADA with whole partitions as "
        "dynamic areas), greedy (nearest unseen cell, no dynamic areas), m-sfmm / mada-sfmm (social "
        "FMM, Sec. 8.4.2), cbdb (Sec. 8.4.1), dd (Dijkstra + DWA, Sec. 8.3.2)",
    )  # planning strategy name (registry in common.planning.strategies)
    follower: str = _cli("paper", choices=tuple(FOLLOWERS),
                         help="path follower: paper (Alg. 4-5) or dwa (dynamic window)")  # follower name
    # number of people; None = the scenario's non-dense preset
    obstacles: int | None = _cli(None, metavar="N", help="number of people (default: the scenario's "
                                 "non-dense preset)")
    # "slow" (v_r/3, w_r/2) or "fast" (v_r, w_r), Sec. 8.1.2
    obstacle_speed: str = _cli("slow", choices=OBSTACLE_SPEEDS, help="people's speed: slow (a third of "
                               "the robot's) or fast (the robot's), Sec. 8.1.2")
    seed: int = _cli(0, metavar="N", help="seeds the people and their placement")  # seeds the simulator
    max_time_s: float = _cli(600.0, option="--max-time", metavar="S")  # time limit, simulated seconds
    dt_s: float = 0.1  # control / simulation period, seconds
    replan_period_s: float = 0.5  # steady low-level replanning period, seconds (Sec. 7.2)
    o_th: float = _cli(O_TH, metavar="F")  # occupancy threshold O_th as a fraction (Sec. 7.2.2)
    safety_factor: float = _cli(SAFETY_FACTOR, metavar="K")  # safety distance in robot radii (Sec. 8.2.3)
    # what the robot remembers of the dynamic areas out of sight (Sec. 8.2.4)
    memory_mode: str = _cli(MEMORY_MODE, choices=MEMORY_MODES)
    # obstacle motion projection horizon, seconds; 0 = off (Sec. 8.3.1)
    projection_s: float = _cli(0.0, option="--projection", metavar="S")
    # monitoring range r_v, metres; None = the scenario's
    visibility_range_m: float | None = _cli(None, option="--visibility", metavar="M",
                                            help="monitoring range r_v, metres (default: the scenario's)")
    start: tuple[float, float, float] | None = _cli(
        None, metavar="X,Y[,YAW]", parse="pose",
        help="robot start x,y[,yaw] in map metres (default: the scenario's)",
    )  # robot start (x, y, yaw); None = the scenario's
    fmm_window_m: float = 5.0  # path wavefront limited to the start-goal box grown by this, metres; 0 = map
    # fresh FMM fronts on big windows run in a coarse corridor first (faster, approximate; fmm/corridor)
    fmm_corridor: bool = _cli(False, flag=True)
    # everything left cut off and no dense area to watch: end after this, s (> the 30 s out-of-sight horizon)
    blocked_wait_s: float = 40.0
    stuck_window_s: float = 60.0  # no progress (motion or new cells) for this long = stuck, seconds
    safety_layer: bool = _cli(
        True, help="the people-aware safety layer after the follower: evade a person about to walk into "
        "the robot instead of stopping in its way (common/follower/people_safety.py)",
    )  # people-aware safety layer after the follower (follower/people_safety.py)
    crowd: str = _cli(
        "paper", choices=CROWDS, help="the people: paper (random manoeuvres that ignore the robot, "
        "Sec. 8.1.2) or reactive (social forces: they avoid each other, and the robot once they see it)",
    )  # the people: "paper" (random manoeuvres, Sec. 8.1.2) or "reactive" (social forces)
    # reactive crowd: share of the people who avoid the robot once they see it
    attentiveness: float = _cli(1.0, metavar="F")
    # -- the components' own configs (sections) ---------------------------------------------------
    robot: RobotConfig = field(default_factory=RobotConfig)  # robot footprint and limits
    paper_follower: PaperFollowerConfig = field(default_factory=PaperFollowerConfig)  # Alg. 4-5
    dwa_follower: DwaConfig = field(default_factory=DwaConfig)  # the dynamic window follower
    people_safety: SafetyLayerConfig = field(default_factory=SafetyLayerConfig)  # with safety_layer on
    detection: DetectionConfig = field(default_factory=DetectionConfig)  # Alg. 3 line 1
    tracking: TrackerConfig = field(default_factory=TrackerConfig)  # trajectories chi_do
    areas: DynamicAreaConfig = field(default_factory=DynamicAreaConfig)  # dynamic areas, Alg. 3 lines 4-7
    high_level: HighLevelConfig = field(default_factory=HighLevelConfig)  # Sec. 7.1
    planning: StrategyConfig = field(default_factory=StrategyConfig)  # the strategy's (with high_level)
    sim: SimConfig = field(default_factory=SimConfig)  # the simulated world (truth side), Sec. 8.1.2
    social_force: SocialForceConfig = field(default_factory=SocialForceConfig)  # with crowd reactive

    def __post_init__(self) -> None:
        for name, cls in SECTIONS:
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        self._check()
        for section, _ in SECTIONS:  # in field order: `planning` takes the bound `high_level`
            values = {name: value_of(self) for s, name, _, value_of in BINDINGS if s == section}
            values = {k: v for k, v in values.items() if v is not None}  # r_v: once resolved
            if values:
                object.__setattr__(self, section, dataclasses.replace(getattr(self, section), **values))

    def _check(self) -> None:
        if not isinstance(self.map, str) or not self.map:
            raise ConfigError("map must be a scenario name or a file path")
        for name in ("strategy", "follower"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ConfigError(f"{name} must be a non-empty name, got {getattr(self, name)!r}")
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

    @property
    def follower_config(self) -> Any:
        """The chosen follower's own config (``<follower>_follower``; None for one without a section)."""
        return getattr(self, f"{self.follower}_follower", None)

    # -- (de)serialisation: the mission config travels as JSON to every service ---------------
    def to_dict(self) -> dict:
        """JSON-ready: the mission fields and a table per section, without the bound fields."""
        data = json.loads(json.dumps(dataclasses.asdict(self)))  # tuples -> lists
        for section, name, _, _ in BINDINGS:
            data[section].pop(name, None)
        return data

    def to_flat(self) -> dict:
        """Every key of `to_dict` flat: ``o_th``, ``paper_follower.turn_gain``, ..."""
        return flatten(self.to_dict())

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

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
    def from_dict(cls, data: Mapping) -> MissionConfig:
        """From mission keys and sections, as tables (``{"dwa_follower": {"n_v": 9}}``, JSON, TOML) or
        flat (``{"dwa_follower.n_v": 9}``); ints in float fields become floats, lists tuples."""
        sections = dict(SECTIONS)
        for key, value in data.items():
            if key in sections and not isinstance(value, Mapping):
                raise ConfigError(f"{key} must be a table of {sections[key].__name__} fields, got {value!r}")
        flat = flatten(data)
        bound = bound_keys()
        types = FIELD_TYPES
        for key in flat:
            if key in bound:
                raise ConfigError(f"{key} is not a setting of its own: the mission sets it from {bound[key]}")
            if key not in types:
                close = difflib.get_close_matches(key, sorted(types), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ConfigError(f"unknown mission config field {key!r}{hint}")
        top: dict[str, Any] = {}
        tables: dict[str, dict[str, Any]] = {}
        for key, value in flat.items():
            value = _coerce(value, types[key])
            section, _, name = key.rpartition(".")
            if section:
                _check_type(key, value, types[key])
            (tables.setdefault(section, {}) if section else top)[name] = value
        try:
            for section, values in tables.items():
                try:
                    top[section] = sections[section](**values)
                except ConfigError as exc:
                    raise ConfigError(f"{section}: {exc}") from None
            return cls(**top)
        except TypeError as exc:
            raise ConfigError(f"mission config: {exc}") from None


# the sections: (field name, the component's config class), in field order
SECTIONS = tuple(
    (f.name, f.default_factory) for f in dataclasses.fields(MissionConfig)
    if f.default_factory is not dataclasses.MISSING
)

# (section, field, what the mission sets it from, its value): the component fields the mission sets,
# each value spelled once (here); these are no options and no sweep keys
BINDINGS = (
    ("areas", "o_th", "o_th", lambda c: c.o_th),
    ("areas", "memory_mode", "memory_mode", lambda c: c.memory_mode),
    ("areas", "projection_s", "projection_s", lambda c: c.projection_s),
    ("areas", "margin_m", "safety_factor x robot.radius_m", lambda c: c.safety_factor * c.robot.radius_m),
    ("high_level", "visibility_range_m", "visibility_range_m", lambda c: c.visibility_range_m),  # resolved
    ("high_level", "v_max_mps", "robot.v_max_mps", lambda c: c.robot.v_max_mps),
    ("planning", "visibility_range_m", "visibility_range_m", lambda c: c.visibility_range_m),  # resolved
    ("planning", "safety_factor", "safety_factor", lambda c: c.safety_factor),
    ("planning", "o_th", "o_th", lambda c: c.o_th),
    ("planning", "high_level", "high_level", lambda c: c.high_level),
    ("sim", "dt_s", "dt_s", lambda c: c.dt_s),
)


def bound_keys() -> dict[str, str]:
    """Flat key of each bound section field -> the mission key(s) it is set from."""
    return {f"{section}.{name}": source for section, name, source, _ in BINDINGS}


def _field_types() -> dict[str, Any]:
    """Flat key -> the field's type (resolved annotation), bound fields included."""
    out: dict[str, Any] = {}
    sections = dict(SECTIONS)
    hints = typing.get_type_hints(MissionConfig)
    for f in dataclasses.fields(MissionConfig):
        if f.name not in sections:
            out[f.name] = hints[f.name]
    for section, cls in SECTIONS:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            out[f"{section}.{f.name}"] = hints[f.name]
    return out


FIELD_TYPES = MappingProxyType(_field_types())  # flat key -> the field's type (read-only)


def flatten(data: Mapping) -> dict:
    """A table of mission keys and section tables -> flat keys (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``)."""
    sections = dict(SECTIONS)
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key in sections and isinstance(value, Mapping):
            out.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            out[key] = value
    return out


def _coerce(value: Any, ftype: Any) -> Any:
    """TOML / JSON values to the field's type where that is exact: int -> float, list -> tuple."""
    args = typing.get_args(ftype)
    tuple_type = next((t for t in (ftype, *args) if typing.get_origin(t) is tuple), None)
    if isinstance(value, (list, tuple)) and tuple_type is not None:
        floats = float in typing.get_args(tuple_type)
        return tuple(float(v) if floats and type(v) is int and abs(v) < 2**53 else v for v in value)
    floaty = ftype is float or (float in args and int not in args)
    if floaty and isinstance(value, int) and not isinstance(value, bool) and abs(value) < 2**53:
        return float(value)
    return value


def _check_type(key: str, value: Any, ftype: Any) -> None:
    """A section value of its field's type (the component's own checks then see only its own kind)."""
    args = typing.get_args(ftype) if typing.get_origin(ftype) is not tuple else (ftype,)
    allowed = args or (ftype,)
    for t in allowed:
        if t is type(None) and value is None:
            return
        if t is bool and isinstance(value, bool):
            return
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if number and (t is float or (t is int and isinstance(value, int))):
            return
        if t is str and isinstance(value, str):
            return
        if typing.get_origin(t) is tuple and isinstance(value, tuple) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return
    words = {bool: "true or false", int: "an integer", float: "a number", str: "a string", type(None): "none"}
    wanted = " or ".join(words.get(t, "numbers") for t in allowed)
    raise ConfigError(f"{key} must be {wanted}, got {value!r}")


def _finite(value: object) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float (JSON can carry one)
        return False


def _positive(value: object) -> bool:
    return _finite(value) and value > 0  # type: ignore[operator]
