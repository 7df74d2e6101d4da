"""Experiment TOML -> the list of missions to run (paper Sec. 8.2, Figs. 18-25). Pure: no processes.

The paper evaluates MADA by launching many simulations while varying one aspect at a time
(Sec. 8.2: strategies, O_th, safety distance, area memory, scenario, obstacle speed and count,
Sec. 8.3.1 projection) and shows box plots of the metrics of Sec. 8.1.4 per group. An experiment
file describes one such figure::

    name = "threshold"                      # required
    description = "O_th 0 / 10 / 100 %"     # optional
    figure = "Fig. 19"                      # optional, the paper's figure it reproduces
    seeds = { start = 0, count = 10 }       # required: a list [0, 1, 2] or {start, count}
    vary = ["o_th", ["map", "obstacles"]]   # optional: one plot per entry; a list entry groups by
                                            # the combination; default: every grid key on its own

    [base]                                  # MissionConfig fields shared by every run
    max_time_s = 600.0
    map = "small"
    paper_follower.wall_saturation_m = 0.6  # a section's field (common.mission.config)

    [grid]                                  # MissionConfig fields -> lists; runs = cartesian product
    strategy = ["madp", "mada"]
    o_th = [0.0, 0.1, 1.0]
    obstacles = ["non_dense", "dense"]      # preset names resolve per map (Scenario.obstacle_presets)

    [[findings]]                            # optional, any number
    text = "With O_th = 10 % MADA collides less than with O_th = 100 %."
    check = { metric = "collided", stat = "rate", lhs = { strategy = "mada", o_th = 0.1 },
              op = "<=", rhs = { strategy = "mada", o_th = 1.0 }, tolerance = 0.02 }

A finding ``check`` compares ``stat`` of ``metric`` over the runs matching the ``lhs`` selector
with the same over ``rhs`` (a selector, or a number) times ``factor`` (default 1). A selector
maps grid (or base) keys to a value or a list of accepted values; keys it omits are pooled, as
in the paper's "total results" of Fig. 18. ``metric`` is a key of `METRICS`; ``stat`` is one of
median, mean, q1, q3, min, max, rate (the share of true values, for ``collided``); ``op`` is one
of ``>= <= > < ==``. ``tolerance`` (default 0, the metric's own unit: a fraction for
monitored_ratio and collided) is what counts as "similar": ``>=`` holds when lhs >= rhs - tol,
``>`` when lhs > rhs + tol, ``<=`` when lhs <= rhs + tol, ``<`` when lhs < rhs - tol and ``==``
when |lhs - rhs| <= tol.

Keys are the mission configuration's flat keys (`common.mission.config_keys`): a mission field
(``o_th``) or a section's field, written as a dotted key or a sub-table (``paper_follower.turn_gain =
[1.0, 1.5]`` in [grid], ``[base.sim]``), in selectors too.

Run ids are the first 16 hex digits of the SHA-256 of the fully resolved `MissionConfig` (its JSON
`MissionConfig.to_dict`, every section included, sorted keys, ints in float fields made floats): the
same mission has the same id whichever way it was written, and any change of the mission (a field,
a default, a component's default, the seed) changes its id.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

from common.errors import ConfigError, UserInputError
from common.mission.config import MissionConfig, bound_keys, flatten
from common.mission.config_keys import config_keys

__all__ = [
    "METRICS",
    "OPS",
    "STATS",
    "Experiment",
    "Finding",
    "FindingCheck",
    "Metric",
    "RunSpec",
    "expand_runs",
    "load_experiment",
    "parse_experiment",
    "run_id_of",
]


@dataclass(frozen=True)
class Metric:
    column: str  # results.csv column (flattened summary key)
    label: str  # axis label, as in the paper's figures
    scale: float = 1.0  # display factor (100 for fractions shown in %)
    rate: bool = False  # a boolean per run: plotted as the share of runs (a bar), not a box


# The metrics of Sec. 8.1.4 as plotted in Figs. 18-25 (first six, in the paper's panel order).
METRICS: Mapping[str, Metric] = MappingProxyType({
    "monitored_ratio": Metric("monitored_ratio", "Monitored (%)", 100.0),
    "collided": Metric("collided", "Collisions (%)", 100.0, rate=True),
    "min_obstacle_distance_m": Metric("min_obstacle_distance_m", "Distance to obstacles (m)"),
    "path_length_m": Metric("path_length_m", "Path length (m)"),
    "mission_time_s": Metric("mission_time_s", "Mission time (s)"),
    "planning_ms.p95": Metric("planning_ms.p95", "Computation time p95 (ms)"),
    "mean_obstacle_distance_m": Metric("mean_obstacle_distance_m", "Mean distance to obstacles (m)"),
    "planning_ms.p50": Metric("planning_ms.p50", "Computation time p50 (ms)"),
    # social metrics (issue 19, common/mission/social_metrics.py)
    "time_personal_space_s": Metric("time_personal_space_s", "Time in personal space (s)"),
    "time_intimate_space_s": Metric("time_intimate_space_s", "Time in intimate space (s)"),
    "min_ttc_s": Metric("min_ttc_s", "Minimum time to collision (s)"),
})
PLOT_METRICS = tuple(list(METRICS)[:6])
SOCIAL_METRICS = ("collided", "time_personal_space_s", "time_intimate_space_s", "min_ttc_s")
STATS = ("median", "mean", "q1", "q3", "min", "max", "rate")
OPS = (">=", "<=", ">", "<", "==")

_TOP_KEYS = frozenset({"name", "description", "figure", "base", "grid", "seeds", "vary", "findings"})
_CHECK_KEYS = frozenset({"metric", "stat", "lhs", "op", "rhs", "tolerance", "factor"})
_SCALAR = (str, int, float, bool)

Selector = Mapping[str, tuple]  # key -> accepted values


@dataclass(frozen=True)
class FindingCheck:
    metric: str  # a key of METRICS
    stat: str  # one of STATS
    lhs: Selector  # runs on the left side: key -> accepted values
    op: str  # one of OPS
    rhs: Selector | float  # runs on the right side, or a constant (the metric's unit)
    tolerance: float = 0.0  # "similar" margin, the metric's unit
    factor: float = 1.0  # the right side is multiplied by this

    def __post_init__(self) -> None:
        if self.metric not in METRICS:
            raise ConfigError(f"finding metric must be one of {', '.join(METRICS)}, got {self.metric!r}")
        if self.stat not in STATS:
            raise ConfigError(f"finding stat must be one of {', '.join(STATS)}, got {self.stat!r}")
        if self.op not in OPS:
            raise ConfigError(f"finding op must be one of {' '.join(OPS)}, got {self.op!r}")
        if not (_finite(self.tolerance) and self.tolerance >= 0):
            raise ConfigError(f"finding tolerance must be a number >= 0, got {self.tolerance!r}")
        if not (_finite(self.factor) and self.factor > 0):
            raise ConfigError(f"finding factor must be a positive number, got {self.factor!r}")
        if not isinstance(self.rhs, Mapping) and not _finite(self.rhs):
            raise ConfigError(f"finding rhs must be a selector table or a number, got {self.rhs!r}")


@dataclass(frozen=True)
class Finding:
    text: str  # the paper's finding, one sentence
    check: FindingCheck | None = None  # how to test it on our runs; None = reported, not checked


@dataclass(frozen=True)
class Experiment:
    name: str  # short name (file stem by convention)
    base: Mapping[str, Any] = field(default_factory=dict)  # MissionConfig fields shared by all runs
    grid: tuple[tuple[str, tuple], ...] = ()  # (MissionConfig field, values), product order
    seeds: tuple[int, ...] = (0,)  # simulator seeds, each run once per seed
    vary: tuple[tuple[str, ...], ...] = ()  # plot / report groupings (grid keys)
    findings: tuple[Finding, ...] = ()  # the paper's findings with their checks
    description: str = ""  # one paragraph
    figure: str | None = None  # the paper's figure, e.g. "Fig. 19"
    source: str = "<experiment>"  # file it came from (error messages)

    def __post_init__(self) -> None:
        where = self.source
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"{where}: name must be a non-empty string")
        known = frozenset(k.key for k in config_keys())
        for key in self.base:
            _check_field(key, where, "base", known)
        seen: set[str] = set()
        for key, values in self.grid:
            _check_field(key, where, "grid", known)
            if key in self.base:
                raise ConfigError(f"{where}: {key!r} is both in [base] and in [grid]; keep one")
            if key in seen:
                raise ConfigError(f"{where}: grid key {key!r} appears twice")
            seen.add(key)
            if len(values) == 0:
                raise ConfigError(f"{where}: grid list {key!r} is empty; give at least one value")
            if len({_canon(v) for v in values}) != len(values):
                raise ConfigError(f"{where}: grid list {key!r} has repeated values")
        if not self.seeds or any(not _is_int(s) or s < 0 for s in self.seeds):
            raise ConfigError(f"{where}: seeds must be a non-empty list of non-negative integers")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"{where}: seeds has repeated values")
        for group in self.vary:
            for key in group:
                if key not in seen:
                    raise ConfigError(f"{where}: vary names {key!r}, which is not a grid key")
        for finding in self.findings:
            if finding.check is not None:
                for side in (finding.check.lhs, finding.check.rhs):
                    if isinstance(side, Mapping):
                        self._check_selector(side)

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)

    @property
    def groupings(self) -> tuple[tuple[str, ...], ...]:
        """The groupings of plots and report: `vary`, or every grid key on its own."""
        if self.vary:
            return self.vary
        return tuple((k,) for k in self.grid_keys)

    def _check_selector(self, selector: Selector) -> None:
        grid = dict(self.grid)
        for key, accepted in selector.items():
            if key in grid:
                known = {_canon(v) for v in grid[key]}
                for value in accepted:
                    if _canon(value) not in known:
                        raise ConfigError(f"{self.source}: selects {key} = {value!r}, not in the grid")
            elif key not in self.base:
                raise ConfigError(f"{self.source}: finding selects {key!r}, not a grid or base key")


@dataclass(frozen=True)
class RunSpec:
    run_id: str  # stable id: hash of the resolved mission config (see the module docstring)
    seed: int  # simulator seed
    params: Mapping[str, Any]  # grid key -> the value as written in the TOML (e.g. "dense")
    config: Mapping[str, Any]  # the resolved MissionConfig as a JSON-ready dict

    def mission_config(self) -> MissionConfig:
        return MissionConfig.from_dict(dict(self.config))

    def to_json(self) -> dict:
        return {"run_id": self.run_id, "seed": self.seed, "params": dict(self.params),
                "config": dict(self.config)}


# -- parsing --------------------------------------------------------------------------------------
def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment TOML (ConfigError with one sentence on any problem)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read experiment file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_experiment(data, source=str(path))


def parse_experiment(data: Mapping[str, Any], *, source: str = "<experiment>") -> Experiment:
    """An `Experiment` from the parsed TOML table ``data``."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        expected = ", ".join(sorted(_TOP_KEYS))
        raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)}; expected {expected}")
    if "name" not in data:
        raise ConfigError(f"{source}: name is required")
    for key in ("name", "description", "figure"):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(f"{source}: {key} must be a string")
    # section fields as tables ([grid.paper_follower]) or dotted keys: flat keys "paper_follower.turn_gain"
    base = flatten(_table(data.get("base", {}), "base", source))
    grid_table = flatten(_table(data.get("grid", {}), "grid", source))
    grid = []
    for key, values in grid_table.items():
        if not isinstance(values, list):
            raise ConfigError(f"{source}: grid {key!r} must be a list of values, got {values!r}")
        grid.append((key, tuple(_freeze(v) for v in values)))
    if "seeds" not in data:
        raise ConfigError(f"{source}: seeds is required (a list, or {{ start = 0, count = 10 }})")
    return Experiment(
        name=data["name"],
        description=data.get("description", ""),
        figure=data.get("figure"),
        base=MappingProxyType({k: _freeze(v) for k, v in base.items()}),
        grid=tuple(grid),
        seeds=_parse_seeds(data["seeds"], source),
        vary=_parse_vary(data.get("vary"), source),
        findings=_parse_findings(data.get("findings", []), source),
        source=source,
    )


def _parse_seeds(spec: Any, source: str) -> tuple[int, ...]:
    if isinstance(spec, list):
        if not spec or not all(_is_int(s) and s >= 0 for s in spec):
            raise ConfigError(f"{source}: seeds must be a non-empty list of integers >= 0, got {spec!r}")
        return tuple(spec)
    if isinstance(spec, dict):
        if set(spec) != {"start", "count"}:
            raise ConfigError(f"{source}: a seeds table needs exactly start and count, got {sorted(spec)}")
        start, count = spec["start"], spec["count"]
        if not (_is_int(start) and start >= 0 and _is_int(count) and count >= 1):
            raise ConfigError(f"{source}: seeds needs start >= 0 and count >= 1 integers, got {spec!r}")
        if count > MAX_RUNS:
            raise ConfigError(f"{source}: seeds count {count} is more than {MAX_RUNS} runs")
        return tuple(range(start, start + count))
    raise ConfigError(f"{source}: seeds must be a list or {{ start = 0, count = 10 }}, got {spec!r}")


def _parse_vary(spec: Any, source: str) -> tuple[tuple[str, ...], ...]:
    if spec is None:
        return ()
    entries = [spec] if isinstance(spec, str) else spec
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{source}: vary must be a key or a non-empty list of keys")
    out = []
    for entry in entries:
        group = (entry,) if isinstance(entry, str) else entry
        if not isinstance(group, (list, tuple)) or not group or not all(isinstance(k, str) for k in group):
            raise ConfigError(f"{source}: vary entries must be keys or lists of keys, got {entry!r}")
        out.append(tuple(group))
    return tuple(out)


def _parse_findings(spec: Any, source: str) -> tuple[Finding, ...]:
    if not isinstance(spec, list):
        raise ConfigError(f"{source}: findings must be an array of tables ([[findings]])")
    out = []
    for i, entry in enumerate(spec):
        where = f"{source}: findings[{i}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("text"), str) or not entry["text"]:
            raise ConfigError(f"{where} needs a text string")
        extra = sorted(set(entry) - {"text", "check"})
        if extra:
            raise ConfigError(f"{where} has unknown key(s) {', '.join(extra)}")
        check = entry.get("check")
        if check is None:
            out.append(Finding(entry["text"]))
            continue
        if not isinstance(check, dict):
            raise ConfigError(f"{where}: check must be a table")
        bad = sorted(set(check) - _CHECK_KEYS)
        missing = sorted({"metric", "stat", "lhs", "op", "rhs"} - set(check))
        if bad or missing:
            raise ConfigError(f"{where}: check has unknown key(s) {bad} or misses {missing}")
        try:
            fc = FindingCheck(
                metric=check["metric"],
                stat=check["stat"],
                lhs=_selector(check["lhs"], where),
                op=check["op"],
                rhs=_selector(check["rhs"], where) if isinstance(check["rhs"], dict) else check["rhs"],
                tolerance=check.get("tolerance", 0.0),
                factor=check.get("factor", 1.0),
            )
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        out.append(Finding(entry["text"], fc))
    return tuple(out)


def _selector(spec: Any, where: str) -> Selector:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: a selector must be a table key = value, got {spec!r}")
    out = {}
    for key, value in flatten(spec).items():
        values = value if isinstance(value, list) else [value]
        if not values or not all(isinstance(v, _SCALAR) for v in values):
            raise ConfigError(f"{where}: selector {key!r} needs scalar values, got {value!r}")
        out[key] = tuple(values)
    return MappingProxyType(out)


# -- expansion ------------------------------------------------------------------------------------
PresetLookup = Callable[[str], Mapping[str, int]]


@lru_cache(maxsize=16)
def _scenario_presets(map_name: str) -> Mapping[str, int]:
    from common.maps.scenario import load_scenario

    return MappingProxyType(dict(load_scenario(map_name).obstacle_presets))


MAX_RUNS = 100_000  # missions one sweep may expand (a seeds count or a grid larger than this is refused)


def count_runs(exp: Experiment) -> int:
    """(grid points) x (seeds), without expanding anything."""
    return math.prod(len(values) for _, values in exp.grid) * len(exp.seeds)


def expand_runs(
    exp: Experiment, *, presets: PresetLookup | None = None, limit: int | None = None
) -> list[RunSpec]:
    """Every (grid point x seed) mission, grid in product order (last key fastest), seeds innermost.

    Lazily, up to ``limit`` runs (``--max-runs``): a 10^6-run grid with ``limit=1`` expands one.
    Without a limit, more than ``MAX_RUNS`` runs are a ConfigError (issue 18: a MemoryError, a hang).

    ``obstacles`` given as a string is a preset name of the run's scenario (``presets(map)``,
    default `Scenario.obstacle_presets` of `load_scenario`). Each config is validated by
    `MissionConfig`; two grid points that give the same mission are a ConfigError.
    """
    total = count_runs(exp)
    if limit is None and total > MAX_RUNS:
        raise ConfigError(f"{exp.source}: the experiment has {total} runs, more than {MAX_RUNS}; "
                          "split it or take the first ones with --max-runs")
    lookup = presets or _scenario_presets
    keys = exp.grid_keys
    runs: list[RunSpec] = []
    where_of: dict[str, dict] = {}
    for combo in itertools.product(*(values for _, values in exp.grid)):
        params = dict(zip(keys, combo, strict=True))
        overrides = {**exp.base, **params}
        overrides = {k: _thaw(v) for k, v in overrides.items()}
        if isinstance(overrides.get("obstacles"), str):
            overrides["obstacles"] = _resolve_preset(overrides, lookup, exp.source)
        for seed in exp.seeds:
            config = _resolve(overrides | {"seed": seed}, exp.source, params)
            rid = run_id_of(config)
            if rid in where_of:
                raise ConfigError(
                    f"{exp.source}: grid points {where_of[rid]} and {params} are the same mission"
                )
            where_of[rid] = params
            runs.append(RunSpec(rid, seed, MappingProxyType({k: _thaw(v) for k, v in params.items()}),
                                MappingProxyType(config)))
            if limit is not None and len(runs) >= limit:
                return runs
    return runs


def run_id_of(config: Mapping[str, Any]) -> str:
    """Stable id of a resolved MissionConfig dict (`RunSpec.config`)."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _resolve_preset(overrides: dict, lookup: PresetLookup, source: str) -> int:
    label = overrides["obstacles"]
    map_name = overrides.get("map", MissionConfig().map)
    try:
        table = lookup(map_name)
    except UserInputError as exc:
        raise ConfigError(f"{source}: cannot resolve obstacles = {label!r}: {exc}") from None
    if label not in table:
        raise ConfigError(
            f"{source}: obstacles = {label!r} is not a preset of scenario {map_name!r} "
            f"({', '.join(sorted(table))})"
        )
    return int(table[label])


def _resolve(overrides: dict, source: str, params: dict) -> dict:
    try:  # (ints in float fields become floats there: 600 and 600.0 are one mission, one id)
        cfg = MissionConfig.from_dict(overrides)
    except ConfigError as exc:
        where = f" at {params}" if params else ""
        raise ConfigError(f"{source}{where}: {exc}") from None
    return cfg.to_dict()


# -- helpers --------------------------------------------------------------------------------------
def _check_field(key: str, where: str, table: str, known: frozenset[str]) -> None:
    if key == "seed":
        raise ConfigError(f"{where}: give seeds with the top-level 'seeds', not in [{table}]")
    if key in (bound := bound_keys()):
        raise ConfigError(f"{where}: [{table}] {key} is not a setting of its own: the mission sets it "
                          f"from {bound[key]}")
    if key not in known:
        close = difflib.get_close_matches(key, sorted(known), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{where}: [{table}] has unknown mission field {key!r}{hint}")


def _table(value: Any, name: str, source: str) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: [{name}] must be a table")
    return value


def _freeze(value: Any) -> Any:
    """TOML lists -> tuples (hashable, immutable); tables -> read-only mappings."""
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, dict):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    return value


def _thaw(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    return value


def _canon(value: Any) -> str:
    """Equality key of a value: 0.1 == 0.10, 1 == 1.0 (as TOML and MissionConfig see them)."""
    v = _thaw(value)
    if _is_int(v):
        v = float(v)
    return json.dumps(v, sort_keys=True)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def matches(params: Mapping[str, Any], selector: Selector, base: Mapping[str, Any] | None = None) -> bool:
    """Whether a run with grid ``params`` (and the experiment ``base``) is selected by ``selector``."""
    for key, accepted in selector.items():
        value = params[key] if key in params else (base or {}).get(key)
        if _canon(value) not in {_canon(a) for a in accepted}:
            return False
    return True


def group_label(params: Mapping[str, Any], keys: Sequence[str]) -> str:
    """'dense' or 'small / dense': the label of a group on the x axis and in the report."""
    return " / ".join(_fmt(params.get(k)) for k in keys) if keys else "all"


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
