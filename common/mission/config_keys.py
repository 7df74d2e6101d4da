"""The keys of the mission configuration, derived from its fields: what the CLI options and the sweep
keys are made of (`services.runtime.mission_options`, `common.experiments.grid`).

One `ConfigKey` per field of `MissionConfig` and of each of its sections, except the section fields
the mission sets itself (`common.mission.config.BINDINGS`). A key's default is the field's default,
its help the field's own one-line comment (or the ``help`` of a mission field's metadata), its
option ``--`` + the key with dashes (``--paper-follower.turn-gain``; a few mission fields keep their
older names: ``--max-time``, ``--projection``, ``--visibility``). Add a field to a component's
config and it is an option and a sweep key.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import textwrap
import tokenize
import typing
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from common.errors import ConfigError
from common.mission.config import SECTIONS, MissionConfig, bound_keys


@dataclass(frozen=True)
class ConfigKey:
    key: str  # flat key: "o_th", "paper_follower.turn_gain" (a sweep key, a --config key)
    section: str | None  # the section's field name in MissionConfig; None for a mission field
    kind: str  # "bool", "int", "float", "str", "floats" (a tuple of numbers) or "pose" (X,Y[,YAW])
    optional: bool  # None is a value ("none" on the command line)
    default: Any  # the field's default (a section's: the component's own)
    help: str  # one line: the field's comment ("" unless asked for, `config_keys`)
    option: str  # the command-line option: "--o-th", "--paper-follower.turn-gain"
    choices: tuple | None = None  # the accepted values, when the field says so
    metavar: str | None = None  # e.g. "S" for seconds
    flag: bool = False  # a store-true switch (``--fmm-corridor``) instead of on / off

    @property
    def dest(self) -> str:
        """The attribute of the parsed options: the option's name with underscores (``max_time`` for
        ``--max-time``, ``paper_follower.turn_gain``)."""
        return self.option[2:].replace("-", "_")

    def parse(self, text: str) -> Any:
        """The value of the option's text (ConfigError for one that is not of the key's kind)."""
        if self.optional and text.strip().lower() == "none":
            return None
        try:
            if self.kind == "int":
                return int(text)
            if self.kind == "float":
                return float(text)
            if self.kind == "floats":
                return tuple(float(v) for v in text.split(","))
        except ValueError:
            raise ConfigError(f"expected {_KIND_WORDS[self.kind]}, got {text!r}") from None
        if self.kind == "pose":
            from common.maps.scenario import parse_start

            pose = parse_start(text)
            return (pose.x_m, pose.y_m, pose.yaw_rad)
        if self.kind == "bool":
            return parse_on_off(text, self.option)
        return text

    def check(self, value: Any) -> None:
        """A mission field's value on its own, as `MissionConfig` checks it (ConfigError); a section's
        fields are checked together, with the mission (some of their limits are between fields)."""
        if self.section is None:
            MissionConfig(**{self.key: value})

    def format(self, value: Any) -> str:
        """The option's text of ``value`` (`parse` gives ``value`` back, floats exactly)."""
        if value is None:
            return "none"
        if self.kind == "bool":
            return "on" if value in (True, "on") else "off"
        if isinstance(value, (tuple, list)):
            return ",".join(repr(float(v)) for v in value)
        if isinstance(value, float):
            return repr(value)
        return str(value)


_KIND_WORDS = MappingProxyType({"int": "an integer", "float": "a number",
                                "floats": "numbers separated by commas"})


def parse_on_off(text: Any, where: str) -> bool:
    """on / off (also true / false, yes / no, TOML booleans) -> bool."""
    if isinstance(text, bool):
        return text
    word = str(text).strip().lower()
    if word in ("on", "true", "yes", "1"):
        return True
    if word in ("off", "false", "no", "0"):
        return False
    raise ConfigError(f"{where}: expected on or off, got {text!r}")


def config_keys(*, with_help: bool = False) -> tuple[ConfigKey, ...]:
    """Every key, the mission's fields first, then each section's in field order; ``with_help``: with
    the fields' comments as help (reading the sources: ~0.1 s; a parser takes them from `FieldHelps`
    when it formats its --help instead)."""
    sections = dict(SECTIONS)
    bound = bound_keys()
    hints = typing.get_type_hints(MissionConfig)
    out = []
    for f in dataclasses.fields(MissionConfig):
        if f.name in sections:
            continue
        meta = f.metadata
        out.append(_key(f.name, None, hints[f.name], f.default, "",
                        option=meta.get("option"), choices=meta.get("choices"), metavar=meta.get("metavar"),
                        flag=bool(meta.get("flag")), kind=meta.get("parse")))
    for section, cls in SECTIONS:
        hints = typing.get_type_hints(cls)
        defaults = cls()
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            if key in bound:
                continue
            out.append(_key(key, section, hints[f.name], getattr(defaults, f.name), "",
                            choices=f.metadata.get("choices")))
    if with_help:
        helps = FieldHelps()
        out = [dataclasses.replace(k, help=helps.text(k)) for k in out]
    return tuple(out)


class FieldHelps:
    """The keys' help texts: a field's ``help`` metadata, else its comment in the class's source,
    read once per class on the first question (the sources are read only when a --help is shown)."""

    def __init__(self) -> None:
        self._comments: dict[type, dict[str, str]] = {}

    def text(self, key: ConfigKey) -> str:
        if key.section is None:
            cls, name = MissionConfig, key.key
            meta = next(f for f in dataclasses.fields(MissionConfig) if f.name == name).metadata
            if meta.get("help"):
                return meta["help"]
        else:
            cls, name = dict(SECTIONS)[key.section], key.key.split(".", 1)[1]
        if cls not in self._comments:
            self._comments[cls] = field_comments(cls)
        return self._comments[cls].get(name, "")


def _key(key: str, section: str | None, ftype: Any, default: Any, help_text: str, *,
         option: str | None = None, choices: tuple | None = None, metavar: str | None = None,
         flag: bool = False, kind: str | None = None) -> ConfigKey:
    args = typing.get_args(ftype)
    optional = type(None) in args
    base = next((a for a in args if a is not type(None)), ftype) if optional else ftype
    if kind is None:
        origin = typing.get_origin(base)
        if base is bool:
            kind = "bool"
        elif base is int:
            kind = "int"
        elif base is float:
            kind = "float"
        elif origin is tuple:
            kind = "floats"
        elif base is str:
            kind = "str"
        else:
            raise ConfigError(f"mission config field {key!r}: no option for its type {ftype!r}")
    return ConfigKey(key=key, section=section, kind=kind, optional=optional, default=default,
                     help=help_text, option=option or "--" + key.replace("_", "-"),
                     choices=tuple(choices) if choices else None, metavar=metavar, flag=flag)


def field_comments(cls: type) -> dict[str, str]:
    """Field name -> its comment in the class's source: the one on its line, else the lines above."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    comments: dict[int, str] = {}  # line -> its comment
    alone: set[int] = set()  # the lines that hold only a comment
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
            if tok.line.lstrip().startswith("#"):
                alone.add(tok.start[0])
    node = ast.parse(source).body[0]
    out = {}
    for stmt in getattr(node, "body", ()):
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        text = comments.get(stmt.end_lineno or stmt.lineno)
        if text is None:  # comment lines right above the field
            above, line = [], stmt.lineno - 1
            while line in alone:
                above.insert(0, comments[line])
                line -= 1
            text = " ".join(above)
        out[stmt.target.id] = text
    return out
