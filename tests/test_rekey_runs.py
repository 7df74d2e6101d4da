"""tools/rekey_runs.py: runs of an earlier code carried into this code's run ids only when the
missions are proven the same (configs agree key by key, re-run missions give the same summary)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from common.mission.behaviour import MISSION_BEHAVIOUR
from services.commands.sweep import run_sweep

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import rekey_runs

TWO = """
name = "two"
description = "two short missions"
seeds = [0]
[base]
map = "small"
max_time_s = 2.0
[grid]
obstacles = [0, 2]
"""


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    """The experiment and its sweep on this code (two missions, run once for the module)."""
    root = tmp_path_factory.mktemp("swept")
    (root / "two.toml").write_text(TWO)
    outcome = run_sweep(root / "two.toml", out=root / "now", jobs=1, stream=None)
    assert outcome.ran == 2
    return root


def _old_folder(swept: Path, tmp_path: Path, edit) -> tuple[Path, Path]:
    """A sweep's folder as an earlier code would have written it: other run ids, a config without a
    key added since (``attentiveness``), no mission-behaviour label, passed through ``edit``."""
    shutil.copytree(swept / "now", tmp_path / "now")
    exp = shutil.copy(swept / "two.toml", tmp_path / "two.toml")
    old = tmp_path / "old"
    old.mkdir()
    lines = []
    for i, line in enumerate((tmp_path / "now" / "runs.jsonl").read_text().splitlines()):
        rec = json.loads(line)
        rec["run_id"] = f"old{i:013d}"
        rec["config"].pop("attentiveness")
        rec.pop("behaviour")
        rec["summary"]["mission_id"] = rec["run_id"]
        lines.append(json.dumps(edit(rec)))
    (old / "runs.jsonl").write_text("\n".join(lines) + "\n")
    return Path(exp), old


def test_the_runs_get_this_codes_ids_once_the_missions_are_the_same(swept, tmp_path, capsys):
    exp, old = _old_folder(swept, tmp_path, lambda r: r)
    assert rekey_runs.main([str(exp), str(old), str(tmp_path / "out"), "--verify", "2"]) == 0
    assert capsys.readouterr().out.count("verified ") == 2
    got = [json.loads(x) for x in (tmp_path / "out" / "runs.jsonl").read_text().splitlines()]
    now = [json.loads(x) for x in (tmp_path / "now" / "runs.jsonl").read_text().splitlines()]
    assert [r["run_id"] for r in got] == [r["run_id"] for r in now]
    assert [r["summary"]["mission_id"] for r in got] == [r["run_id"] for r in now]
    assert [r["config"] for r in got] == [r["config"] for r in now]
    assert all(r["behaviour"] == MISSION_BEHAVIOUR for r in got)  # now this code's missions
    # the sweep on this code then has nothing left to run
    outcome = run_sweep(exp, out=tmp_path / "out", jobs=1, stream=None)
    assert (outcome.ran, outcome.total) == (0, 2)


def test_a_changed_mission_or_config_is_refused_and_nothing_written(swept, tmp_path, capsys):
    def other_result(rec):
        rec["summary"]["monitored_ratio"] = 0.5
        return rec

    exp, old = _old_folder(swept, tmp_path, other_result)
    assert rekey_runs.main([str(exp), str(old), str(tmp_path / "a"), "--verify", "1"]) == 1
    assert "differs on this code: monitored_ratio" in capsys.readouterr().err
    assert not (tmp_path / "a" / "runs.jsonl").exists()

    def other_config(rec):
        rec["config"]["max_time_s"] = 3.0
        return rec

    (tmp_path / "b").mkdir()
    exp, old = _old_folder(swept, tmp_path / "b", other_config)
    assert rekey_runs.main([str(exp), str(old), str(tmp_path / "c")]) == 1
    assert "the config changed (max_time_s: 3.0 -> 2.0)" in capsys.readouterr().err
    assert not (tmp_path / "c" / "runs.jsonl").exists()
