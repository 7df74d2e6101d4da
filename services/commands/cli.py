"""`mada`: the command line of the stack.

    mada mission   one mission in one process (writes summary.json, mission.rrd, summary.png)
    mada offline   the offline partition and graph of a map (offline.png, offline.json)
    mada up        the same mission as separate processes over Zenoh (see services/commands/launcher.py)
    mada bench     planning-cycle and whole-mission timings
    mada sweep     an experiment grid of missions: runs.jsonl, results.csv, box plots, report.md

User errors (bad map, bad option) print one line on stderr and exit with code 2; a mistyped
command, choice or option comes with a suggestion. `mada` alone prints this usage.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from common.errors import UserInputError
from services.runtime.mission_options import (
    _non_negative_int,
    _positive_float,
    add_mission_options,
    add_restart_options,
    add_viewer_options,
    config_defaults,
)

EXIT_USAGE = 2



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


def _cpu_latency(text: str) -> int | str:
    from services.commands.cpu_latency import parse_latency

    try:
        value = parse_latency(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return "off" if value is None else value


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `mada` parser; with ``command`` only that command's parser gets the mission options (they
    import every component's config, ~0.6 s that `mada --version`, `offline` or `sweep` need not pay)."""
    def mission_options(p: argparse.ArgumentParser, name: str) -> None:
        if command is None or command == name:
            add_mission_options(p)

    parser = _Parser(
        prog="mada", description=__doc__.split("\n\nUser errors")[0],
        epilog="`mada COMMAND --help` lists a command's options, their choices and defaults.",
    )
    parser.add_argument("--version", action="version", version=version_text())
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    p = sub.add_parser("mission", help="run one mission in one process")
    mission_options(p, "mission")
    p.add_argument("--out", type=Path, default=Path("out/mission"), help="output folder")
    p.add_argument("--no-rrd", action="store_true", help="do not write mission.rrd")
    add_viewer_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress line; print only the summary path")

    p = sub.add_parser("up", help="run the mission as separate processes over Zenoh on loopback")
    mission_options(p, "up")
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
    p.add_argument(
        "--reuse", type=Path, action="append", default=None, metavar="DIR",
        help="take the runs another sweep's folder DIR already holds (the same run id is the same "
        "mission: e.g. Fig. 22-24's grids from Fig. 18's runs); repeatable",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return parser


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse; with ``--config FILE.toml`` the file's values become the defaults and argv is parsed
    again, so that an option on the command line wins over the file."""
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(next((w for w in words if not w.startswith("-")), ""))
    args = parser.parse_args(argv)
    if getattr(args, "config", None) is not None:
        defaults, _ = config_defaults(args.config)
        sub = parser._subparsers._group_actions[0].choices[args.command]  # type: ignore[union-attr]
        sub.set_defaults(**defaults)
        args = parser.parse_args(argv)
    return args


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        build_parser("").print_help()
        return EXIT_USAGE
    try:
        args = parse_args(argv)
    except UserInputError as exc:
        sys.stderr.write(f"mada: error: {exc}\n")
        return EXIT_USAGE
    if args.command is None:
        build_parser("").print_help()
        return EXIT_USAGE
    try:
        if args.command == "mission":
            from services.commands.mission_cmd import run_mission_command

            return run_mission_command(args)
        if args.command == "up":
            from services.commands.launcher import run_up_command

            return run_up_command(args)
        if args.command == "offline":
            from services.commands.mission_cmd import run_offline_command

            return run_offline_command(args)
        if args.command == "bench":
            from services.commands.bench import run_bench_command

            return run_bench_command(args)
        if args.command == "sweep":
            from services.commands.sweep import run_sweep_command

            return run_sweep_command(args)
    except UserInputError as exc:
        sys.stderr.write(f"mada: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("mada: interrupted\n")
        return 130
    return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
