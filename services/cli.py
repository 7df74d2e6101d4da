"""`mada`: the command line of the stack.

    mada mission   one mission in one process (writes summary.json, mission.rrd, summary.png)
    mada offline   the offline partition and graph of a map (offline.png, offline.json)
    mada up        the same mission as separate processes over Zenoh (see services/launcher.py)
    mada bench     planning-cycle and whole-mission timings
    mada sweep     an experiment grid of missions: runs.jsonl, results.csv, box plots, report.md

User errors (bad map, bad option) print one line on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from common.errors import UserInputError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump) and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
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


def add_mission_options(p: argparse.ArgumentParser) -> None:
    """The options shared by `mada mission`, `mada up` and the services."""
    p.add_argument(
        "--map", default="small", help="small | large | PATH.toml (scenario) | PATH.yaml (ROS map)"
    )
    p.add_argument("--strategy", default="mada", help="planning strategy (default: mada)")
    p.add_argument("--follower", default="paper", help="path follower (default: paper)")
    p.add_argument(
        "--obstacles",
        type=_non_negative_int,
        default=None,
        help="number of people (default: the scenario's non-dense preset)",
    )
    p.add_argument("--obstacle-speed", choices=("slow", "fast"), default="slow")
    p.add_argument("--seed", type=_non_negative_int, default=0)
    p.add_argument("--max-time", type=_positive_float, default=600.0, help="time limit, simulated seconds")
    p.add_argument("--o-th", type=_fraction, default=0.10, help="occupancy threshold O_th as a fraction")
    p.add_argument("--safety-factor", type=float, default=1.5, help="safety distance in robot radii")
    p.add_argument(
        "--memory-mode",
        default="forget_empty_areas",
        choices=("keep_all", "forget_empty_areas", "forget_all", "forget_in_sight"),
    )
    p.add_argument("--projection", type=float, default=0.0, help="obstacle motion projection horizon, s")
    p.add_argument("--visibility", type=_positive_float, default=None, help="monitoring range r_v, m")
    p.add_argument("--start", default=None, help="robot start x,y[,yaw] in map metres")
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
        visibility_range_m=args.visibility,
        start=start,
        fmm_corridor=args.fmm_corridor,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mada", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("mission", help="run one mission in one process")
    add_mission_options(p)
    p.add_argument("--out", type=Path, default=Path("out/mission"), help="output folder")
    p.add_argument("--no-rrd", action="store_true", help="do not write mission.rrd")
    p.add_argument("--connect", default=None, help="stream to a running Rerun viewer (gRPC URL)")
    p.add_argument("--quiet", action="store_true", help="print only the summary path")

    p = sub.add_parser("up", help="run the mission as separate processes over Zenoh on loopback")
    add_mission_options(p)
    p.add_argument(
        "--out", type=Path, default=Path("out/up"), help="folder of summary.json and trajectory.csv"
    )
    p.add_argument("--recordings", type=Path, default=Path("recordings"), help="folder of the .rrd files")
    p.add_argument("--robot", default="robot", help="robot namespace of the keys")
    p.add_argument("--no-rrd", action="store_true", help="do not write recordings")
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
    p.add_argument("--map", default="small")
    p.add_argument("--out", type=Path, default=Path("out/offline"))

    p = sub.add_parser("bench", help="measure planning-cycle and whole-mission timings")
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for a smoke run)")

    p = sub.add_parser("sweep", help="run an experiment grid of missions (paper Sec. 8.2, see experiments/)")
    p.add_argument("experiment", type=Path, help="experiment TOML (see experiments/README.md)")
    p.add_argument(
        "--jobs", type=_non_negative_int, default=None, help="parallel missions (default: CPU count)"
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/sweeps/<experiment>)")
    p.add_argument("--executor", choices=("local", "dask"), default="local")
    p.add_argument("--scheduler", default=None, help="dask scheduler address, with --executor dask")
    p.add_argument(
        "--max-runs", type=_non_negative_int, default=None, help="only the first K runs (smoke tests)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
