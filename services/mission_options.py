"""The mission options shared by `mada mission`, `mada up` and the services, and `--config FILE.toml`.

Each option is a `MissionConfig` field (`_OPTION_OF`) and takes its default from that field, so a
default is written once (in `common.mission.config`, the paper's values in `common.defaults`).
Light imports only: `mada --help` never imports the planners or zenoh.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import tomllib
from pathlib import Path
from types import MappingProxyType

from common.defaults import MEMORY_MODES
from common.errors import ConfigError
from common.mission.config import CROWDS, OBSTACLE_SPEEDS, MissionConfig

# every MissionConfig field with a plain default (the robot has a factory): the options' defaults
_DEFAULT = MappingProxyType(
    {f.name: f.default for f in dataclasses.fields(MissionConfig) if f.default is not dataclasses.MISSING}
)
# The registries' names (common.planning.strategies.STRATEGIES, common.follower.FOLLOWERS), spelled
# here so that `mada --help` does not import the planners; tests/test_cli.py checks they agree.
STRATEGY_NAMES = ("mada", "madp", "greedy", "m-sfmm", "mada-sfmm", "cbdb", "dd")
FOLLOWER_NAMES = ("paper", "dwa")
# a running viewer's default address (`rerun` with no arguments listens there)
VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text}")
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text}")
    return value


def add_restart_options(p: argparse.ArgumentParser) -> None:
    """The crash-and-restart options of `mada up` (kept here so that the CLI never imports zenoh)."""
    p.add_argument(
        "--state-dir",
        type=Path,
        default=None,
        help="every service keeps its state in DIR/<mission_id>/ (env MADA_STATE_DIR)",
    )
    p.add_argument(
        "--restart",
        type=int,
        default=None,
        metavar="N",
        help="start a service that died again, up to N times per service; it resumes from its state "
        "(default state dir: <out>/state) (env MADA_RESTART)",
    )


def add_mission_options(p: argparse.ArgumentParser, *, config_file: bool = True) -> None:
    """The options shared by `mada mission`, `mada up` and the services. ``config_file=False`` leaves
    out ``--config FILE.toml`` (the bridge's ``--config`` is a bridge TOML with a [mission] table)."""
    if config_file:
        _add_config_option(p)
    _add_mission_fields(p)


def _add_config_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="mission parameters from a TOML file, with the keys of a sweep's [base] (MissionConfig "
        "fields: map, strategy, seed, max_time_s, o_th, ...); options given on the command line win",
    )


def _add_mission_fields(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--map", default=_DEFAULT["map"],
        help="small | large | PATH.toml (scenario, see docs/scenarios.md) | PATH.yaml (ROS map)",
    )
    p.add_argument(
        "--strategy", default=_DEFAULT["strategy"], choices=STRATEGY_NAMES,
        help="planning strategy: mada (the paper's method), madp (MADA with whole partitions as "
        "dynamic areas), greedy (nearest unseen cell, no dynamic areas), m-sfmm / mada-sfmm "
        "(social FMM, Sec. 8.4.2), cbdb (Sec. 8.4.1), dd (Dijkstra + DWA, Sec. 8.3.2)",
    )
    p.add_argument(
        "--follower", default=_DEFAULT["follower"], choices=FOLLOWER_NAMES,
        help="path follower: paper (Alg. 4-5) or dwa (dynamic window)",
    )
    p.add_argument(
        "--obstacles",
        type=_non_negative_int,
        default=_DEFAULT["obstacles"],
        metavar="N",
        help="number of people (default: the scenario's non-dense preset)",
    )
    p.add_argument(
        "--obstacle-speed", choices=OBSTACLE_SPEEDS, default=_DEFAULT["obstacle_speed"],
        help="people's speed: slow (a third of the robot's) or fast (the robot's), Sec. 8.1.2",
    )
    p.add_argument("--seed", type=_non_negative_int, default=_DEFAULT["seed"], metavar="N",
                   help="seeds the people and their placement")
    p.add_argument("--max-time", type=_positive_float, default=_DEFAULT["max_time_s"], metavar="S",
                   help="time limit, simulated seconds")
    p.add_argument("--o-th", type=_fraction, default=_DEFAULT["o_th"], metavar="F",
                   help="occupancy threshold O_th as a fraction (Sec. 7.2.2)")
    p.add_argument("--safety-factor", type=float, default=_DEFAULT["safety_factor"], metavar="K",
                   help="safety distance in robot radii (Sec. 8.2.3)")
    p.add_argument(
        "--memory-mode",
        default=_DEFAULT["memory_mode"],
        choices=MEMORY_MODES,
        help="what the robot remembers of the dynamic areas out of sight (Sec. 8.2.4)",
    )
    p.add_argument("--projection", type=float, default=_DEFAULT["projection_s"], metavar="S",
                   help="obstacle motion projection horizon, seconds; 0 = off (Sec. 8.3.1)")
    p.add_argument(
        "--safety-layer", choices=("on", "off"), default="on" if _DEFAULT["safety_layer"] else "off",
        help="the people-aware safety layer after the follower: evade a person about to walk into "
        "the robot instead of stopping in its way (common/follower/people_safety.py)",
    )
    p.add_argument(
        "--crowd", choices=CROWDS, default=_DEFAULT["crowd"],
        help="the people: paper (random manoeuvres that ignore the robot, Sec. 8.1.2) or reactive "
        "(social forces: they avoid each other, and the robot once they see it)",
    )
    p.add_argument("--attentiveness", type=_fraction, default=_DEFAULT["attentiveness"], metavar="F",
                   help="reactive crowd: share of the people who avoid the robot once they see it")
    p.add_argument("--visibility", type=_positive_float, default=_DEFAULT["visibility_range_m"], metavar="M",
                   help="monitoring range r_v, metres (default: the scenario's)")
    p.add_argument(
        "--start", default=_DEFAULT["start"], metavar="X,Y[,YAW]",
        help="robot start x,y[,yaw] in map metres (default: the scenario's)",
    )
    p.add_argument(
        "--fmm-corridor",
        action="store_true",
        help="fresh FMM fronts on big windows run in a coarse corridor first (faster, approximate)",
    )


def mission_config_from_args(args: argparse.Namespace) -> MissionConfig:
    """The MissionConfig of the mission options (and of the ``--config`` file's other fields)."""
    from common.maps.scenario import parse_start

    values = {name: getattr(args, dest) for name, dest in _OPTION_OF.items()}
    values["safety_layer"] = values["safety_layer"] in ("on", True)  # the option says on / off
    if values["start"] is not None:
        pose = parse_start(values["start"])
        values["start"] = (pose.x_m, pose.y_m, pose.yaw_rad)
    return MissionConfig(**values, **config_extra(args))


# -- --config FILE.toml ---------------------------------------------------------------------------
# MissionConfig field -> the option's dest, for the fields that have an option
_OPTION_OF = {
    "map": "map", "strategy": "strategy", "follower": "follower", "obstacles": "obstacles",
    "obstacle_speed": "obstacle_speed", "seed": "seed", "max_time_s": "max_time", "o_th": "o_th",
    "safety_factor": "safety_factor", "memory_mode": "memory_mode", "projection_s": "projection",
    "visibility_range_m": "visibility", "start": "start", "fmm_corridor": "fmm_corridor",
    "safety_layer": "safety_layer", "crowd": "crowd", "attentiveness": "attentiveness",
}


def read_config_file(path: Path) -> dict:
    """The mission table of a ``--config`` file: top-level MissionConfig keys, or a ``[base]`` table."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--config {path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"--config {path}: not a readable TOML file ({exc})") from None
    if set(data) == {"base"} or ("base" in data and isinstance(data["base"], dict) and "grid" in data):
        data = data["base"]  # an experiment file: its shared mission
    known = {f.name for f in dataclasses.fields(MissionConfig)} - {"robot"}
    unknown = sorted(set(data) - known)
    if unknown:
        close = difflib.get_close_matches(unknown[0], sorted(known), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"--config {path}: unknown key(s) {', '.join(unknown)}{hint}")
    return data


def config_defaults(path: Path) -> tuple[dict, dict]:
    """(option defaults, MissionConfig fields without an option) of a ``--config`` file."""
    data = read_config_file(path)
    if isinstance(data.get("obstacles"), str):  # a preset name, as in sweeps: resolved on the map
        from common.maps.scenario import load_scenario

        presets = load_scenario(str(data.get("map", "small"))).obstacle_presets
        if data["obstacles"] not in presets:
            raise ConfigError(f"--config {path}: obstacles {data['obstacles']!r} is not a preset of the map "
                              f"(presets: {', '.join(presets)})")
        data["obstacles"] = int(presets[data["obstacles"]])
    if isinstance(data.get("start"), list):
        data["start"] = ",".join(str(v) for v in data["start"])
    if isinstance(data.get("safety_layer"), bool):  # TOML true / false -> the option's on / off
        data["safety_layer"] = "on" if data["safety_layer"] else "off"
    defaults = {_OPTION_OF[k]: v for k, v in data.items() if k in _OPTION_OF}
    extra = {k: v for k, v in data.items() if k not in _OPTION_OF}
    return defaults, extra


def config_extra(args: argparse.Namespace) -> dict:
    """The ``--config`` file's fields that have no option (dt_s, replan_period_s, ...)."""
    if getattr(args, "config", None) is None or getattr(args, "config_is_mission", True) is False:
        return {}
    if getattr(args, "config_extra", None) is None:
        args.config_extra = config_defaults(args.config)[1]
    return dict(args.config_extra)


def add_viewer_options(p: argparse.ArgumentParser) -> None:
    """A live view: stream to a running viewer (--connect [URL]) or start one (--spawn)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--connect", nargs="?", const=VIEWER_URL, default=None, metavar="URL",
        help=f"stream to a running Rerun viewer (instead of .rrd files); URL is "
        f"rerun+http://HOST:PORT/proxy, default {VIEWER_URL} (what `rerun` listens on)",
    )
    g.add_argument("--spawn", action="store_true", help="start a Rerun viewer and stream to it")

