"""tools/findings_index.py: every finding of the experiments in one table, from the runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from common.experiments.grid import expand_runs, load_experiment
from common.experiments.results import record_line

TOOL = Path(__file__).resolve().parents[1] / "tools" / "findings_index.py"
EXP = """
name = "pair"
figure = "Fig. 99"
seeds = [0, 1, 2]
[grid]
strategy = ["greedy", "mada"]
map = ["small"]
[[findings]]
text = "MADA monitors more than Greedy."
[findings.check]
metric = "monitored_ratio"
stat = "median"
lhs = { strategy = "mada" }
op = ">"
rhs = { strategy = "greedy" }
[[findings]]
text = "MADA collides less than Greedy."
[findings.check]
metric = "collided"
stat = "rate"
lhs = { strategy = "mada" }
op = "<"
rhs = { strategy = "greedy" }
"""


def _tool():
    spec = importlib.util.spec_from_file_location("findings_index", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sweep(tmp_path: Path, monitored: dict[str, float], collided: dict[str, bool], finished: int) -> Path:
    toml = tmp_path / "pair.toml"
    toml.write_text(EXP)
    folder = tmp_path / "results" / "pair"
    folder.mkdir(parents=True)
    lines = []
    for spec in expand_runs(load_experiment(toml))[:finished]:
        s = spec.params["strategy"]
        summary = {"monitored_ratio": monitored[s] + 0.01 * spec.seed, "collided": collided[s]}
        lines.append(record_line({"run_id": spec.run_id, "status": "ok", "seed": spec.seed,
                                  "params": dict(spec.params), "summary": summary, "duration_s": 1.0}))
    (folder / "runs.jsonl").write_bytes(b"".join(lines))
    return toml


def test_each_finding_is_one_row_with_our_figures_and_whether_it_holds(tmp_path, capsys) -> None:
    toml = _sweep(tmp_path, {"greedy": 0.5, "mada": 0.9}, {"greedy": True, "mada": True}, finished=6)
    other = tmp_path / "other.toml"
    other.write_text(EXP.replace('name = "pair"', 'name = "other"').replace("Fig. 99", "Fig. 98"))
    results = tmp_path / "results"
    assert _tool().main([f"{toml}={results / 'pair'}", str(other), "--base", str(results)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| Fig.")][1:]
    assert len(rows) == 4
    monitors, collides, not_run, _ = rows
    assert "strategy=mada 91 % (n=3) > strategy=greedy 51 % (n=3)" in monitors
    assert "| yes | 6 / 6 |" in monitors
    assert "[pair](pair/report.md)" in monitors
    assert "rate collided: strategy=mada 100 % (n=3) < strategy=greedy 100 % (n=3)" in collides
    assert "| **no** |" in collides  # both always collide: "less" fails
    assert not_run.startswith("| Fig. 98 |") and "| not run | 0 / 6 | not run |" in not_run


def test_a_partial_sweep_says_how_many_runs_finished(tmp_path, capsys) -> None:
    toml = _sweep(tmp_path, {"greedy": 0.5, "mada": 0.9}, {"greedy": False, "mada": False}, finished=3)
    assert _tool().main([f"{toml}={tmp_path / 'results' / 'pair'}", "--base", str(tmp_path / "results")]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert all("| 3 / 6 |" in row and "| n/a |" in row for row in rows)  # no mada run yet


def test_a_missing_file_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    assert _tool().main([str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("findings_index: error:") and "nope.toml" in err[0]
