"""The mission options shared by `mada mission`, `mada up` and the simulator and bridge services, and
`--config FILE.toml`.

Every option is a key of the mission configuration (`common.mission.config_keys`): a field of
`MissionConfig` or of one of its sections, with the field's default and its comment as help. So a
field added to a component's config is an option with no line here; a default is written once, in
the field (the paper's values in `common.defaults`). The mission configuration is imported when
the options are built, not with this module: it imports every component (~0.6 s), which `mada
--version` or `mada offline` need not pay.
"""

from __future__ import annotations

import argparse
import difflib
import functools
import tomllib
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

from common.errors import ConfigError, UserInputError

if TYPE_CHECKING:
    from common.mission.config import MissionConfig
    from common.mission.config_keys import ConfigKey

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
        help="mission parameters from a TOML file, with the keys of a sweep's [base]: the options' names "
        "with underscores (map, seed, max_time_s, o_th, ...) and section tables ([paper_follower], "
        "[sim], ...); options given on the command line win",
    )


def _add_mission_fields(p: argparse.ArgumentParser) -> None:
    from common.mission.config import SECTIONS
    from common.mission.config_keys import FieldHelps, config_keys

    if p.usage is None:  # the options are many: listed by --help, not in every usage line
        p.usage = "%(prog)s [OPTION ...]"
    groups: dict[str, argparse._ArgumentGroup] = {}
    classes = dict(SECTIONS)
    helps = FieldHelps()  # the help texts are read from the sources only if --help is shown
    for key in config_keys():
        target: argparse.ArgumentParser | argparse._ArgumentGroup = p
        if key.section is not None:
            if key.section not in groups:
                doc = (classes[key.section].__doc__ or "").strip().splitlines()
                title = f"{key.section} ({classes[key.section].__name__})"
                groups[key.section] = p.add_argument_group(title, doc[0] if doc and not doc[0].startswith(
                    classes[key.section].__name__ + "(") else None)
            target = groups[key.section]
        help_text = functools.partial(_escaped_help, helps, key)
        if key.flag:
            target.add_argument(key.option, dest=key.dest, action=_GivenTrue, help=help_text)
        elif key.kind == "bool":
            target.add_argument(key.option, dest=key.dest, action=_Given, choices=("on", "off"),
                                default="on" if key.default else "off", help=help_text)
        else:
            metavar = None if key.choices else key.metavar or _METAVARS[key.kind]
            target.add_argument(key.option, dest=key.dest, action=_Given, type=_option_type(key),
                                default=key.default, choices=key.choices, metavar=metavar, help=help_text)


def _escaped_help(helps, key) -> str:
    return helps.text(key).replace("%", "%%")


class _LazyHelp:
    """An action whose ``help`` may be a callable, called the first time the help is read (when a
    --help is formatted; parsing never reads it)."""

    @property
    def help(self):
        text = self.__dict__.get("_help")
        if callable(text):
            text = self.__dict__["_help"] = text()
        return text

    @help.setter
    def help(self, value) -> None:
        self.__dict__["_help"] = value


GIVEN = "mission_options_given"  # the parsed options' set of the mission options' dests on the command line


def _note_given(namespace: argparse.Namespace, dest: str) -> None:
    given = getattr(namespace, GIVEN, None)
    if given is None:
        given = set()
        setattr(namespace, GIVEN, given)
    given.add(dest)


class _Given(_LazyHelp, argparse._StoreAction):
    """Stores the value and notes that the option was on the command line (a --config file's value
    then does not replace it)."""

    def __call__(self, parser, namespace, values, option_string=None):
        super().__call__(parser, namespace, values, option_string)
        _note_given(namespace, self.dest)


class _GivenTrue(_LazyHelp, argparse._StoreTrueAction):
    def __call__(self, parser, namespace, values, option_string=None):
        super().__call__(parser, namespace, values, option_string)
        _note_given(namespace, self.dest)


_METAVARS = MappingProxyType({"int": "N", "float": "X", "floats": "A,B", "str": "NAME", "pose": "X,Y[,YAW]"})


def _option_type(key: ConfigKey):
    def parse(text: str):
        try:
            value = key.parse(text)
            key.check(value)
        except UserInputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return value

    parse.__name__ = key.kind  # argparse's "invalid <kind> value"
    return parse


def mission_config_from_args(args: argparse.Namespace) -> MissionConfig:
    """The MissionConfig of the mission options; a ``--config`` file's values count for the options
    not on the command line (also where the parser did not take the file's values as its defaults,
    as the simulator's does not)."""
    from common.mission.config import MissionConfig
    from common.mission.config_keys import config_keys, parse_on_off

    from_file: dict = {}
    if getattr(args, "config", None) is not None and getattr(args, "config_is_mission", True) is not False:
        from_file = config_defaults(args.config)[0]
    given = getattr(args, GIVEN, None) or set()
    values = {}
    for key in config_keys():
        value = getattr(args, key.dest, key.default)
        if key.dest in from_file and key.dest not in given:
            value = from_file[key.dest]
            if key.kind == "pose" and isinstance(value, str):
                value = key.parse(value)
        if key.kind == "bool" and not key.flag:
            value = parse_on_off(value, key.option)  # the option says on / off
        values[key.key] = value
    return MissionConfig.from_dict(values)


def mission_argv(args: argparse.Namespace) -> list[str]:
    """The mission options of ``args`` that differ from their defaults, as a command line (what
    `mada up` passes on to the simulator)."""
    from common.mission.config_keys import config_keys

    out: list[str] = []
    for key in config_keys():
        value = getattr(args, key.dest, key.default)
        if key.flag:
            out += [key.option] if value else []
        elif key.format(value) != key.format(key.default):
            out += [key.option, key.format(value)]
    return out


# -- --config FILE.toml ---------------------------------------------------------------------------
def read_config_file(path: Path) -> dict:
    """The mission keys of a ``--config`` file, flat: top-level keys and section tables
    (``[paper_follower]`` or ``paper_follower.turn_gain = ...``), or an experiment's ``[base]``."""
    from common.mission.config import bound_keys, flatten
    from common.mission.config_keys import config_keys

    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--config {path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"--config {path}: not a readable TOML file ({exc})") from None
    if set(data) == {"base"} or ("base" in data and isinstance(data["base"], dict) and "grid" in data):
        data = data["base"]  # an experiment file: its shared mission
    data = flatten(data)
    known = sorted(k.key for k in config_keys())
    bound = bound_keys()
    for key in data:
        if key in bound:
            raise ConfigError(f"--config {path}: {key} is not a setting of its own: the mission sets it "
                              f"from {bound[key]}")
    unknown = sorted(set(data) - set(known))
    if unknown:
        close = difflib.get_close_matches(unknown[0], known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"--config {path}: unknown key(s) {', '.join(unknown)}{hint}")
    return data


def config_defaults(path: Path) -> tuple[dict, dict]:
    """(option defaults by dest, {}) of a ``--config`` file: every mission key is an option."""
    from common.mission.config_keys import config_keys

    data = read_config_file(path)
    if isinstance(data.get("obstacles"), str):  # a preset name, as in sweeps: resolved on the map
        from common.maps.scenario import load_scenario

        presets = load_scenario(str(data.get("map", "small"))).obstacle_presets
        if data["obstacles"] not in presets:
            raise ConfigError(f"--config {path}: obstacles {data['obstacles']!r} is not a preset of the map "
                              f"(presets: {', '.join(presets)})")
        data["obstacles"] = int(presets[data["obstacles"]])
    keys = {k.key: k for k in config_keys()}
    defaults = {}
    for name, value in data.items():
        key = keys[name]
        if key.kind == "pose" and isinstance(value, list):
            value = ",".join(str(v) for v in value)  # parsed as the option is
        elif key.kind == "bool" and not key.flag and isinstance(value, bool):
            value = "on" if value else "off"  # TOML true / false -> the option's on / off
        defaults[key.dest] = value
    return defaults, {}


def add_viewer_options(p: argparse.ArgumentParser) -> None:
    """A live view: stream to a running viewer (--connect [URL]) or start one (--spawn)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--connect", nargs="?", const=VIEWER_URL, default=None, metavar="URL",
        help=f"stream to a running Rerun viewer (instead of .rrd files); URL is "
        f"rerun+http://HOST:PORT/proxy, default {VIEWER_URL} (what `rerun` listens on)",
    )
    g.add_argument("--spawn", action="store_true", help="start a Rerun viewer and stream to it")

