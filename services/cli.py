"""`mada`: the command line of the stack.

    mada mission   one mission in one process (writes summary.json, mission.rrd, summary.png)
    mada offline   the offline partition and graph of a map (offline.png, offline.json)
    mada up        the same mission as separate processes over Zenoh (see services/launcher.py)
    mada bench     planning-cycle and whole-mission timings
    mada sweep     an experiment grid of missions: runs.jsonl, results.csv, box plots, report.md

User errors (bad map, bad option) print one line on stderr and exit with code 2; a mistyped
command, choice or option comes with a suggestion. `mada` alone prints this usage.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import re
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path

from common.errors import UserInputError

EXIT_USAGE = 2

# The registries' names (common.planning.strategies.STRATEGIES, common.follower.FOLLOWERS), spelled
# here so that `mada --help` does not import the planners; tests/test_cli.py checks they agree.
STRATEGY_NAMES = ("mada", "madp", "greedy", "m-sfmm", "mada-sfmm", "cbdb", "dd")
FOLLOWER_NAMES = ("paper", "dwa")
MEMORY_MODES = ("keep_all", "forget_empty_areas", "forget_all", "forget_in_sight")  # common.mission.config
# a running viewer's default address (`rerun` with no arguments listens there)
VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


def version_text() -> str:
    from importlib.metadata import PackageNotFoundError, version

    def v(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    py = ".".join(str(x) for x in sys.version_info[:3])
    return f"mada {v('mada')} (rerun-sdk {v('rerun-sdk')}, eclipse-zenoh {v('eclipse-zenoh')}, Python {py})"


def suggestion(message: str, parser: argparse.ArgumentParser | None = None) -> str:
    """'; did you mean ...?' for argparse's invalid-choice and unknown-option messages, else ''."""
    m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
    if m:
        choices = re.findall(r"'([^']*)'", m.group(2)) or [c.strip() for c in m.group(2).split(",")]
        close = difflib.get_close_matches(m.group(1), choices, n=1, cutoff=0.5)
        return f"; did you mean {close[0]!r}?" if close else ""
    m = re.search(r"unrecognized arguments: (.*)", message)
    if m and parser is not None:
        parsers = {"": parser}
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                parsers.update(a.choices)  # `mada mission --seeed`: the top parser reports it
        owners: dict[str, list[str]] = {}
        for name, q in parsers.items():
            for a in q._actions:
                for o in a.option_strings:
                    if o[:2] == "--":
                        owners.setdefault(o, []).append(name)
        for word in m.group(1).split():
            option = word.split("=")[0]
            if option in owners:  # a real option, of another command: say whose
                names = ", ".join(f"'mada {n}'" if n else "'mada'" for n in owners[option])
                return f"; {option} is an option of {names}"
            close = difflib.get_close_matches(option, sorted(owners), n=1, cutoff=0.6)
            if close:
                return f"; did you mean {close[0]!r}?"
    return ""


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's layout; shows each option's default (when it has one worth showing)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        nothing = action.default is None or action.default is False or action.default == argparse.SUPPRESS
        if "%(default)" in text or "default:" in text or nothing:
            return text
        if action.option_strings and action.nargs != 0:
            return f"{text} (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump), a suggestion for a mistyped word, exit code 2."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}{suggestion(message, self)}\n")
        raise SystemExit(EXIT_USAGE)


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


def _cpu_latency(text: str) -> int | str:
    from services.cpu_latency import parse_latency

    try:
        value = parse_latency(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return "off" if value is None else value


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
        "--map", default="small",
        help="small | large | PATH.toml (scenario, see docs/scenarios.md) | PATH.yaml (ROS map)",
    )
    p.add_argument(
        "--strategy", default="mada", choices=STRATEGY_NAMES,
        help="planning strategy: mada (the paper's method), madp (MADA with whole partitions as "
        "dynamic areas), greedy (nearest unseen cell, no dynamic areas), m-sfmm / mada-sfmm "
        "(social FMM, Sec. 8.4.2), cbdb (Sec. 8.4.1), dd (Dijkstra + DWA, Sec. 8.3.2)",
    )
    p.add_argument(
        "--follower", default="paper", choices=FOLLOWER_NAMES,
        help="path follower: paper (Alg. 4-5) or dwa (dynamic window)",
    )
    p.add_argument(
        "--obstacles",
        type=_non_negative_int,
        default=None,
        metavar="N",
        help="number of people (default: the scenario's non-dense preset)",
    )
    p.add_argument(
        "--obstacle-speed", choices=("slow", "fast"), default="slow",
        help="people's speed: slow (a third of the robot's) or fast (the robot's), Sec. 8.1.2",
    )
    p.add_argument("--seed", type=_non_negative_int, default=0, metavar="N",
                   help="seeds the people and their placement")
    p.add_argument("--max-time", type=_positive_float, default=600.0, metavar="S",
                   help="time limit, simulated seconds")
    p.add_argument("--o-th", type=_fraction, default=0.10, metavar="F",
                   help="occupancy threshold O_th as a fraction (Sec. 7.2.2)")
    p.add_argument("--safety-factor", type=float, default=1.5, metavar="K",
                   help="safety distance in robot radii (Sec. 8.2.3)")
    p.add_argument(
        "--memory-mode",
        default="forget_empty_areas",
        choices=MEMORY_MODES,
        help="what the robot remembers of the dynamic areas out of sight (Sec. 8.2.4)",
    )
    p.add_argument("--projection", type=float, default=0.0, metavar="S",
                   help="obstacle motion projection horizon, seconds; 0 = off (Sec. 8.3.1)")
    p.add_argument(
        "--safety-layer", choices=("on", "off"), default="on",
        help="the people-aware safety layer after the follower: evade a person about to walk into "
        "the robot instead of stopping in its way (common/follower/people_safety.py)",
    )
    p.add_argument(
        "--crowd", choices=("paper", "reactive"), default="paper",
        help="the people: paper (random manoeuvres that ignore the robot, Sec. 8.1.2) or reactive "
        "(social forces: they avoid each other, and the robot once they see it)",
    )
    p.add_argument("--attentiveness", type=_fraction, default=1.0, metavar="F",
                   help="reactive crowd: share of the people who avoid the robot once they see it")
    p.add_argument("--visibility", type=_positive_float, default=None, metavar="M",
                   help="monitoring range r_v, metres (default: the scenario's)")
    p.add_argument(
        "--start", default=None, metavar="X,Y[,YAW]",
        help="robot start x,y[,yaw] in map metres (default: the scenario's)",
    )
    p.add_argument(
        "--fmm-corridor",
        action="store_true",
        help="fresh FMM fronts on big windows run in a coarse corridor first (faster, approximate)",
    )


def mission_config_from_args(args: argparse.Namespace):
    from common.maps.scenario import parse_start
    from common.mission.config import MissionConfig

    start = None
    if args.start is not None:
        pose = parse_start(args.start)
        start = (pose.x_m, pose.y_m, pose.yaw_rad)
    return MissionConfig(
        map=args.map,
        strategy=args.strategy,
        follower=args.follower,
        obstacles=args.obstacles,
        obstacle_speed=args.obstacle_speed,
        seed=args.seed,
        max_time_s=args.max_time,
        o_th=args.o_th,
        safety_factor=args.safety_factor,
        memory_mode=args.memory_mode,
        projection_s=args.projection,
        safety_layer=args.safety_layer == "on",
        crowd=args.crowd,
        attentiveness=args.attentiveness,
        visibility_range_m=args.visibility,
        start=start,
        fmm_corridor=args.fmm_corridor,
        **config_extra(args),
    )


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
    from common.errors import ConfigError
    from common.mission.config import MissionConfig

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
    from common.errors import ConfigError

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


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mada", description=__doc__.split("\n\nUser errors")[0],
        epilog="`mada COMMAND --help` lists a command's options, their choices and defaults.",
    )
    parser.add_argument("--version", action="version", version=version_text())
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    p = sub.add_parser("mission", help="run one mission in one process")
    add_mission_options(p)
    p.add_argument("--out", type=Path, default=Path("out/mission"), help="output folder")
    p.add_argument("--no-rrd", action="store_true", help="do not write mission.rrd")
    add_viewer_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress line; print only the summary path")

    p = sub.add_parser("up", help="run the mission as separate processes over Zenoh on loopback")
    add_mission_options(p)
    p.add_argument(
        "--out", type=Path, default=Path("out/up"), help="folder of summary.json and trajectory.csv"
    )
    p.add_argument("--recordings", type=Path, default=Path("recordings"), help="folder of the .rrd files")
    p.add_argument("--robot", default="robot", help="robot namespace of the keys")
    p.add_argument("--no-rrd", action="store_true", help="do not write recordings")
    add_viewer_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--timeout", type=_positive_float, default=3600.0, help="wall-clock limit, seconds")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="real-time mode (the world runs at wall-clock speed; default: lockstep)",
    )
    p.add_argument(
        "--cpu-latency-us",
        type=_cpu_latency,
        default=None,
        help="hold this CPU wake-up latency bound (PM QoS) during the mission, or 'off' "
        "(default: 0 in lockstep, off in real time) (env MADA_CPU_LATENCY_US)",
    )
    add_restart_options(p)

    p = sub.add_parser("offline", help="draw the offline partition and graph of a map")
    p.add_argument("--map", default="small", help="small | large | PATH.toml | PATH.yaml")
    p.add_argument("--out", type=Path, default=Path("out/offline"), help="output folder")

    p = sub.add_parser("bench", help="measure planning-cycle and whole-mission timings")
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for a smoke run)")
    p.add_argument("--quiet", action="store_true", help="no progress line (there is none off a terminal)")

    p = sub.add_parser("sweep", help="run an experiment grid of missions (paper Sec. 8.2, see experiments/)")
    p.add_argument("experiment", type=Path, help="experiment TOML (see experiments/README.md)")
    p.add_argument(
        "--jobs", type=_non_negative_int, default=None, help="parallel missions (default: CPU count)"
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/sweeps/<experiment>)")
    p.add_argument("--executor", choices=("local", "dask"), default="local", help="where the missions run")
    p.add_argument("--scheduler", default=None, help="dask scheduler address, with --executor dask")
    p.add_argument(
        "--max-runs", type=_non_negative_int, default=None, help="only the first K runs (smoke tests)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return parser


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse; with ``--config FILE.toml`` the file's values become the defaults and argv is parsed
    again, so that an option on the command line wins over the file."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "config", None) is not None:
        defaults, extra = config_defaults(args.config)
        sub = parser._subparsers._group_actions[0].choices[args.command]  # type: ignore[union-attr]
        sub.set_defaults(**defaults)
        args = parser.parse_args(argv)
        args.config_extra = extra
    return args


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        build_parser().print_help()
        return EXIT_USAGE
    try:
        args = parse_args(argv)
    except UserInputError as exc:
        sys.stderr.write(f"mada: error: {exc}\n")
        return EXIT_USAGE
    if args.command is None:
        build_parser().print_help()
        return EXIT_USAGE
    try:
        if args.command == "mission":
            from services.mission_cmd import run_mission_command

            return run_mission_command(args)
        if args.command == "up":
            from services.launcher import run_up_command

            return run_up_command(args)
        if args.command == "offline":
            from services.mission_cmd import run_offline_command

            return run_offline_command(args)
        if args.command == "bench":
            from services.bench import run_bench_command

            return run_bench_command(args)
        if args.command == "sweep":
            from services.sweep import run_sweep_command

            return run_sweep_command(args)
    except UserInputError as exc:
        sys.stderr.write(f"mada: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("mada: interrupted\n")
        return 130
    return EXIT_USAGE


def print_summary(summary: dict, *, out: Path | None = None) -> None:
    keys = (
        "map",
        "strategy",
        "seed",
        "obstacles",
        "end_reason",
        "monitored_ratio",
        "collided",
        "path_length_m",
        "mission_time_s",
        "min_obstacle_distance_m",
        "planning_ms",
        "steps",
        "wall_time_s",
    )
    print(json.dumps({k: summary.get(k) for k in keys}, indent=1))
    if out is not None:
        print(f"wrote {out}")


if __name__ == "__main__":
    raise SystemExit(main())
