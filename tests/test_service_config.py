"""The typed service configuration (services/runtime/service_config.py): built once from a process's
options."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from common.errors import ConfigError
from services.runtime.service_base import ServiceParser, add_service_options, add_state_options
from services.runtime.service_config import RecordingConfig, ServiceConfig


def _args(argv: list[str], *, state: bool = True):
    p = ServiceParser(prog="mada-test")
    add_service_options(p)
    if state:
        add_state_options(p)
    return p.parse_args(argv)


def test_the_options_become_one_frozen_config(monkeypatch, tmp_path):
    for name in ("MADA_STATE_DIR", "MADA_VIEWER", "MADA_REALTIME", "MADA_RECORDINGS"):
        monkeypatch.delenv(name, raising=False)
    args = _args(["--realtime", "--startup-timeout", "7", "--step-timeout", "3", "--no-rrd",
                  "--recordings", str(tmp_path / "rec"), "--state-dir", str(tmp_path / "st"),
                  "--snapshot-s", "0.5"])
    cfg = ServiceConfig.from_args("planner", args, options=lambda a: ("own", a.step_timeout))
    assert cfg.name == "planner" and cfg.realtime
    assert (cfg.startup_timeout_s, cfg.step_timeout_s) == (7.0, 3.0)
    assert cfg.recording.folder == tmp_path / "rec"
    assert not cfg.recording.enabled and cfg.recording.viewer is None
    assert cfg.state is not None and cfg.state_dir == tmp_path / "st" and cfg.state.snapshot_s == 0.5
    assert cfg.options == ("own", 3.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.realtime = False  # type: ignore[misc]


def test_without_state_options_or_state_dir_there_is_no_state(monkeypatch):
    for name in ("MADA_STATE_DIR", "MADA_RECORDINGS"):
        monkeypatch.delenv(name, raising=False)
    assert ServiceConfig.from_args("bridge", _args([], state=False)).state is None
    cfg = ServiceConfig.from_args("perception", _args([]))
    assert cfg.state is None and cfg.state_dir is None and cfg.options is None
    assert cfg.recording == RecordingConfig(Path("recordings"), enabled=True, viewer=cfg.recording.viewer)


@pytest.mark.parametrize("field", ["startup_timeout_s", "step_timeout_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_a_timeout_that_never_or_always_fires_is_refused(field, value):
    with pytest.raises(ConfigError):
        ServiceConfig(name="x", **{field: value})
