"""`mada sweep` (paper Sec. 8.2): experiment grids, runs.jsonl resume bookkeeping, results, report,
the local and dask executors, interruption."""

from __future__ import annotations

import csv
import functools
import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.errors import ConfigError
from common.experiments.grid import PLOT_METRICS, Experiment, expand_runs, load_experiment, parse_experiment
from common.experiments.results import (
    collect_groups,
    describe_outcome,
    evaluate_finding,
    flatten,
    format_csv,
    parse_runs,
    record_line,
    render_report,
    results_rows,
)
from common.mission.behaviour import MISSION_BEHAVIOUR
from services.commands.progress import RunsProgress, format_runs_progress
from services.commands.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[1]
PRESETS = {"small": {"non_dense": 10, "dense": 25}, "large": {"non_dense": 20, "dense": 40}}

TINY = """
name = "tiny"
description = "four short missions"
figure = "Fig. 24"
seeds = [0, 1]
[base]
map = "small"
max_time_s = 5.0
[grid]
obstacles = [2, 4]
[[findings]]
text = "Nobody collides in five seconds."
check = { metric = "collided", stat = "rate", lhs = {}, op = "<=", rhs = 0.0 }
[[findings]]
text = "Fewer people, as much seen."
[findings.check]
metric = "monitored_ratio"
stat = "median"
lhs = { obstacles = 2 }
op = ">="
rhs = { obstacles = 4 }
tolerance = 0.05
"""


def _exp(text: str) -> Experiment:
    import tomllib

    return parse_experiment(tomllib.loads(text), source="test.toml")


def _lookup(name: str):
    return PRESETS[name]


# -- grid expansion -------------------------------------------------------------------------------
def test_cartesian_product_size_order_and_presets() -> None:
    exp = _exp("""
name = "g"
seeds = { start = 3, count = 2 }
[base]
max_time_s = 10
[grid]
map = ["small", "large"]
obstacles = ["non_dense", "dense", 7]
o_th = [0, 0.1]
""")
    runs = expand_runs(exp, presets=_lookup)
    assert len(runs) == 2 * 3 * 2 * 2
    assert [r.seed for r in runs[:4]] == [3, 4, 3, 4]  # seeds innermost
    assert runs[0].params == {"map": "small", "obstacles": "non_dense", "o_th": 0}
    resolved = {(r.params["map"], r.params["obstacles"]): r.config["obstacles"] for r in runs}
    assert resolved == {("small", "non_dense"): 10, ("small", "dense"): 25, ("small", 7): 7,
                        ("large", "non_dense"): 20, ("large", "dense"): 40, ("large", 7): 7}
    assert all(r.config["max_time_s"] == 10.0 and isinstance(r.config["max_time_s"], float) for r in runs)
    assert runs[0].config["o_th"] == 0.0 and isinstance(runs[0].config["o_th"], float)
    assert len({r.run_id for r in runs}) == len(runs)
    assert runs[5].mission_config().seed == runs[5].seed


def test_builtin_presets_resolve_from_scenarios() -> None:
    exp = _exp('name = "p"\nseeds = [0]\n[grid]\nmap = ["small", "large"]\nobstacles = ["dense"]\n')
    assert [r.config["obstacles"] for r in expand_runs(exp)] == [25, 40]


def test_run_ids_are_stable_and_mean_the_mission() -> None:
    a = expand_runs(_exp('name = "a"\nseeds = [0, 1]\n[base]\nmap = "small"\n[grid]\no_th = [0.1, 1]\n'
                         'safety_factor = [1, 1.5]\n'), presets=_lookup)
    again = expand_runs(_exp('name = "a"\nseeds = [0, 1]\n[base]\nmap = "small"\n[grid]\no_th = [0.1, 1]\n'
                             'safety_factor = [1, 1.5]\n'), presets=_lookup)
    assert [r.run_id for r in a] == [r.run_id for r in again]
    # other key order, 1 written as 1.0, a grid value moved to base: the same missions, the same ids
    b = expand_runs(_exp('name = "b"\nseeds = [1, 0]\n[grid]\nsafety_factor = [1.5, 1.0]\n'
                         'o_th = [1.0, 0.10]\nmap = ["small"]\n'), presets=_lookup)
    assert {r.run_id for r in a} == {r.run_id for r in b}
    assert a[0].run_id != a[1].run_id  # only the seed differs
    assert all(len(r.run_id) == 16 and int(r.run_id, 16) >= 0 for r in a)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('seeds = [0]\n', "name is required"),
        ('name = "x"\n', "seeds is required"),
        ('name = "x"\nseeds = [0]\ncolour = 1\n', "unknown key"),
        ('name = "x"\nseeds = [0]\n[grid]\nspeed = ["slow"]\n', "unknown mission field 'speed'"),
        ('name = "x"\nseeds = [0]\n[base]\nstrateg = "mada"\n', "unknown mission field 'strateg'"),
        ('name = "x"\nseeds = [0]\n[grid]\no_th = []\n', "grid list 'o_th' is empty"),
        ('name = "x"\nseeds = [0]\n[grid]\no_th = 0.1\n', "must be a list"),
        ('name = "x"\nseeds = [0]\n[grid]\no_th = [0.1, 0.10]\n', "repeated values"),
        ('name = "x"\nseeds = [0]\n[base]\no_th = 0.1\n[grid]\no_th = [0.2]\n', "both in"),
        ('name = "x"\nseeds = []\n', "seeds"),
        ('name = "x"\nseeds = [-1]\n', "seeds"),
        ('name = "x"\nseeds = [1, 1]\n', "repeated"),
        ('name = "x"\nseeds = { start = 0 }\n', "start and count"),
        ('name = "x"\nseeds = { start = 0, count = 0 }\n', "count >= 1"),
        ('name = "x"\nseeds = "all"\n', "seeds must be"),
        ('name = "x"\nseeds = [0]\n[grid]\nseed = [1, 2]\n', "top-level 'seeds'"),
        ('name = "x"\nseeds = [0]\nvary = "o_th"\n', "not a grid key"),
        ('name = "x"\nseeds = [0]\n[grid]\no_th = [0.1]\n[[findings]]\ntext = "t"\n'
         'check = { metric = "speed", stat = "median", lhs = {}, op = ">=", rhs = 0 }\n', "metric must be"),
        ('name = "x"\nseeds = [0]\n[grid]\no_th = [0.1]\n[[findings]]\ntext = "t"\n'
         'check = { metric = "collided", stat = "rate", lhs = { o_th = 0.5 }, op = ">=", rhs = 0 }\n',
         "not in the grid"),
        ('name = "x"\nseeds = [0]\n[grid]\no_th = [0.1]\n[[findings]]\ntext = "t"\n'
         'check = { metric = "collided", stat = "rate", lhs = {}, op = "=>", rhs = 0 }\n', "op must be"),
    ],
)
def test_validation_errors_are_one_sentence(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        expand_runs(_exp(text), presets=_lookup)
    assert "\n" not in str(info.value)


def test_expansion_errors() -> None:
    with pytest.raises(ConfigError, match="not a preset of scenario 'small'"):
        expand_runs(_exp('name = "x"\nseeds = [0]\n[grid]\nobstacles = ["crowded"]\n'), presets=_lookup)
    with pytest.raises(ConfigError, match="o-th must be a fraction"):
        expand_runs(_exp('name = "x"\nseeds = [0]\n[grid]\no_th = [2.0]\n'), presets=_lookup)
    with pytest.raises(ConfigError, match="same mission"):
        expand_runs(_exp('name = "x"\nseeds = [0]\n[grid]\nobstacles = [10, "non_dense"]\n'), presets=_lookup)


def test_shipped_experiments_parse_and_expand() -> None:
    files = sorted((ROOT / "experiments").glob("*.toml"))
    names = {f.stem for f in files}
    figures = {"strategies", "threshold", "safety", "memory", "scenarios", "speed", "count", "projection"}
    assert figures <= names
    sizes = {}
    for path in files:
        exp = load_experiment(path)
        runs = expand_runs(exp, presets=_lookup)
        assert runs and len({r.run_id for r in runs}) == len(runs)
        assert exp.figure and exp.findings
        sizes[path.stem] = len(runs)
    assert sizes["strategies"] == 3 * 2 * 2 * 2 * 10


# -- runs.jsonl -----------------------------------------------------------------------------------
def test_parse_runs_ignores_a_partial_last_line_and_keeps_the_last_record() -> None:
    lines = [record_line({"run_id": "a", "status": "failed"}), record_line({"run_id": "b", "status": "ok"}),
             record_line({"run_id": "a", "status": "ok", "x": 1})]
    data = b"".join(lines)
    state = parse_runs(data + b'{"run_id": "c", "sta')
    assert list(state.records) == ["b", "a"] and state.records["a"]["x"] == 1
    assert state.valid_bytes == len(data) and state.dropped_tail
    assert state.done_ids() == {"a", "b"}
    state = parse_runs(data[:-1])  # the last line lost only its newline: still partial
    assert state.records["a"]["status"] == "failed" and state.valid_bytes == len(lines[0]) + len(lines[1])
    bad = parse_runs(b"not json\n" + lines[1] + b"[1]\n")
    assert bad.bad_lines == 2 and list(bad.records) == ["b"] and not bad.dropped_tail


@settings(max_examples=60, deadline=None)
@given(st.lists(st.text(max_size=12), min_size=1, max_size=6), st.data())
def test_parse_runs_any_cut_keeps_exactly_the_complete_lines(ids: list[str], data) -> None:
    lines = [record_line({"run_id": f"r{i}{s}", "status": "ok", "s": s}) for i, s in enumerate(ids)]
    blob = b"".join(lines)
    cut = data.draw(st.integers(0, len(blob)))
    state = parse_runs(blob[:cut])
    ends = [sum(map(len, lines[: i + 1])) for i in range(len(lines))]
    assert list(state.records) == [f"r{i}{s}" for i, s in enumerate(ids) if ends[i] <= cut]
    assert state.valid_bytes == max([e for e in ends if e <= cut], default=0)
    assert state.bad_lines == 0


# -- results, findings, report --------------------------------------------------------------------
def _fake(exp: Experiment, values: dict) -> tuple[list, dict]:
    """runs of ``exp`` and records whose summary sets monitored_ratio / collided from ``values``."""
    runs = expand_runs(exp, presets=_lookup)
    records = {}
    for r in runs:
        mon, col = values[(r.params["strategy"], r.seed)]
        summary = {"monitored_ratio": mon, "collided": col, "min_obstacle_distance_m": 1.0 + mon,
                   "path_length_m": 10.0, "mission_time_s": 60.0, "planning_ms": {"p50": 5.0, "p95": 9.0}}
        records[r.run_id] = {"run_id": r.run_id, "status": "ok", "seed": r.seed, "params": dict(r.params),
                             "summary": summary, "duration_s": 1.0}
    return runs, records


STRAT = """
name = "s"
figure = "Fig. 18"
seeds = [0, 1, 2]
[grid]
strategy = ["greedy", "mada"]
map = ["small"]
"""


def test_findings_known_answers() -> None:
    exp = _exp(STRAT)
    values = {("greedy", 0): (0.5, True), ("greedy", 1): (0.6, False), ("greedy", 2): (0.7, True),
              ("mada", 0): (0.55, False), ("mada", 1): (0.58, False), ("mada", 2): (0.9, True)}
    runs, records = _fake(exp, values)

    def check(**kw):
        spec = {"metric": "monitored_ratio", "stat": "median", "lhs": {"strategy": "mada"}, "op": ">=",
                "rhs": {"strategy": "greedy"}} | kw
        e = parse_experiment({"name": "s", "seeds": [0, 1, 2], "grid": {"strategy": ["greedy", "mada"],
                              "map": ["small"]}, "findings": [{"text": "t", "check": spec}]})
        return evaluate_finding(e.findings[0].check, e, runs, records)

    out = check()  # medians 0.58 vs 0.6
    assert out.status == "fails" and out.lhs == pytest.approx(0.58) and out.rhs == pytest.approx(0.6)
    assert out.n_lhs == out.n_rhs == 3
    assert check(tolerance=0.05).status == "holds"
    assert check(op=">", tolerance=0.0, stat="mean").status == "holds"  # 0.677 > 0.6
    assert check(op=">", tolerance=0.1, stat="mean").status == "fails"
    assert check(metric="collided", stat="rate", op="<").status == "holds"  # 1/3 < 2/3
    assert check(op="==", rhs=0.58).status == "holds"
    halved = check(op="<=", factor=0.9)  # 0.58 <= 0.9 × 0.6 = 0.54
    assert halved.status == "fails" and halved.rhs == pytest.approx(0.6)
    assert halved.bound == pytest.approx(0.54)
    spec = {"metric": "monitored_ratio", "stat": "median", "lhs": {"strategy": "mada"}, "op": "<=",
            "rhs": {"strategy": "greedy"}}
    with_factor, without = (
        parse_experiment({"name": "s", "seeds": [0], "grid": {"strategy": ["greedy", "mada"]},
                          "findings": [{"text": "t", "check": spec | kw}]}).findings[0].check
        for kw in ({"factor": 0.9}, {}))
    assert describe_outcome(with_factor, halved) == (  # each side its own figure, then the bound
        "median monitored_ratio: strategy=mada 58 % (n=3) <= 0.9 × strategy=greedy 60 % (n=3) = 54 %")
    assert describe_outcome(without, out) == (
        "median monitored_ratio: strategy=mada 58 % (n=3) <= strategy=greedy 60 % (n=3)")
    assert check(lhs={"strategy": ["greedy", "mada"]}, stat="max", op="==", rhs=0.9).status == "holds"
    records.pop(runs[0].run_id), records.pop(runs[1].run_id), records.pop(runs[2].run_id)
    assert check().status == "n/a"


def test_groups_rows_csv_and_report() -> None:
    exp = _exp(STRAT + '[[findings]]\ntext = "MADA sees as much as Greedy."\n'
               '[findings.check]\nmetric = "monitored_ratio"\nstat = "median"\nlhs = { strategy = "mada" }\n'
               'op = ">="\nrhs = { strategy = "greedy" }\ntolerance = 0.05\n')
    values = {(s, k): (0.1 * (k + 1) + (0.3 if s == "mada" else 0.0), k == 0) for s in ("greedy", "mada")
              for k in range(3)}
    runs, records = _fake(exp, values)
    by_map = collect_groups(exp, runs, records, ("map",))
    assert [(g.label, g.colour, g.n_ok) for g in by_map] == [("small", "greedy", 3), ("small", "mada", 3)]
    assert by_map[1].values["monitored_ratio"].tolist() == pytest.approx([0.4, 0.5, 0.6])
    by_strategy = collect_groups(exp, runs, records, ("strategy",))
    assert [(g.label, g.colour) for g in by_strategy] == [("greedy", None), ("mada", None)]
    rows = results_rows(runs, records)
    assert rows[0]["grid.strategy"] == "greedy" and rows[0]["planning_ms.p95"] == 9.0
    table = list(csv.DictReader(format_csv(rows).splitlines()))
    assert len(table) == 6 and float(table[-1]["monitored_ratio"]) == pytest.approx(0.6)
    report = render_report(exp, runs, records, plots={("map",): "plots/by_map.png"})
    assert "| 1 | MADA sees as much as Greedy. (Fig. 18) |" in report and "| yes |" in report
    assert "![map](plots/by_map.png)" in report
    assert "| small | mada | 3 | 0 | 50 [45, 55] | 33.3 % |" in report
    assert flatten({"a": 1, "b": {"c": 2, "d": {"e": 3}}}) == {"a": 1, "b.c": 2, "b.d.e": 3}


def test_sweep_figure_writes_a_png(tmp_path: Path) -> None:
    from services.viz.sweep_plots import sweep_figure

    exp = _exp(STRAT)
    runs, records = _fake(exp, {(s, k): (0.5, False) for s in ("greedy", "mada") for k in range(3)})
    path = sweep_figure(collect_groups(exp, runs, records, ("map",)), tmp_path / "p" / "x.png", title="t")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_legend_counts_the_missions_of_one_box() -> None:
    from services.viz.sweep_plots import _mission_counts

    assert _mission_counts([20, 20], 0) == "20 missions per box, 40 in all"
    assert _mission_counts([12, 20, 19], 2) == "12-20 missions per box, 51 in all, 2 failed"
    assert _mission_counts([7], 0) == "7 missions"


def test_group_names_wrap_to_their_share_of_the_panel() -> None:
    from services.viz.sweep_plots import _tick_texts

    four = ["keep all", "forget empty areas", "forget all", "forget areas in sight"]
    assert _tick_texts(four) == ["keep all", "forget\nempty areas", "forget all", "forget\nareas in\nsight"]
    assert _tick_texts(["non-dense", "dense"]) == ["non-dense", "dense"]  # room enough: unchanged
    assert _tick_texts(["MADA-SFMM\npaper"] * 6) == ["MADA-SFMM\npaper"] * 6  # no word is cut


def test_sweep_figure_speaks_words_names_every_mark_and_marks_collisions() -> None:
    import matplotlib.pyplot as plt

    from services.viz.sweep_plots import PANELS, STRATEGY_COLOURS, build_sweep_figure

    exp = _exp(STRAT.replace('map = ["small"]', 'map = ["small"]\nobstacles = ["non_dense", "dense"]'))
    values = {(s, k): (0.2 + 0.1 * k, k == 0) for s in ("greedy", "mada") for k in range(3)}
    runs, records = _fake(exp, values)
    groups = collect_groups(exp, runs, records, ("obstacles",))
    assert [g.collided["monitored_ratio"].tolist() for g in groups] == [[True, False, False]] * 4
    fig = build_sweep_figure(groups, title="Fig. 18 (s): missions grouped by people")
    try:
        legend = [t.get_text() for t in fig.legends[0].get_texts()]
        # 3 seeds in each of 2 boxes per strategy: the legend counts what one box summarises
        assert legend[:2] == ["Greedy (3 missions per box, 6 in all)", "MADA (3 missions per box, 6 in all)"]
        assert any(t.startswith("cross: a mission that") for t in legend)
        assert {"line: median", "triangle: mean"} <= set(legend)
        axes = fig.axes
        assert [ax.get_title() for ax in axes] == [PANELS[m][0] for m in PLOT_METRICS]
        assert all(ax.get_ylabel().endswith(("(%)", "(m)", "(s)", "(ms)")) for ax in axes)
        ticks = [t.get_text() for t in axes[0].get_xticklabels()]
        assert ticks == ["non-dense", "dense"] and axes[0].get_xlabel() == "People"
        # one black cross per collided run on the panels a collision explains, none on planning time
        def crosses(ax):
            return sum(len(c.get_offsets()) for c in ax.collections if c.get_offsets().size)
        assert crosses(axes[0]) == 4 and crosses(axes[5]) == 0
        faces = {matplotlib_hex(p.get_facecolor()) for p in axes[1].patches}
        assert faces == {STRATEGY_COLOURS["greedy"], STRATEGY_COLOURS["mada"]}
    finally:
        plt.close(fig)


def matplotlib_hex(rgba) -> str:
    import matplotlib.colors

    return matplotlib.colors.to_hex(rgba[:3])


def test_progress_line() -> None:
    line = format_runs_progress(name="sweep t", done=3, total=10, failed=1, skipped=2, elapsed_s=65,
                                durations_s=[10.0, 30.0, 20.0], slots=2)
    # 1 run in 65 s = 55.4 runs/h; 7 left in rounds of 2: 4 x the median 20 s
    assert line == ("sweep t: 3/10 done (2 resumed) · 1 failed · 7 remaining · 55.4 runs/h · "
                    "elapsed 0:01:05 · ETA 0:01:20")
    fast = format_runs_progress(name="bench", done=5, total=8, failed=0, skipped=0, elapsed_s=20,
                                durations_s=[4.0], slots=1, unit="stages")
    assert "3 remaining · 15.0 stages/min · elapsed 0:00:20 · ETA 0:00:12" in fast  # 900/h
    first = format_runs_progress(name="t", done=0, total=4, failed=0, skipped=0, elapsed_s=0,
                                 durations_s=[], slots=1)
    assert first.endswith("4 remaining · ? runs/h · elapsed 0:00:00 · ETA ?")
    last = format_runs_progress(name="t", done=4, total=4, failed=0, skipped=0, elapsed_s=3600,
                                durations_s=[900.0], slots=1)
    assert "0 remaining · 4.0 runs/h" in last and last.endswith("ETA 0:00:00")


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_runs_progress_one_line_per_run_off_a_terminal_and_redrawn_on_one() -> None:
    log = _Stream(tty=False)
    p = RunsProgress("sweep t", 3, skipped=1, stream=log)
    p.start()
    p.tick()  # nothing while waiting, off a terminal
    p.finished(ok=True, duration_s=4.0, note="abc timeout in 4 s")
    p.finished(ok=False, note="def FAILED")
    p.close()
    lines = log.getvalue().split("\n")
    assert "\r" not in log.getvalue() and lines[-1] == "" and len(lines) == 4
    assert lines[0].startswith("sweep t: 1/3 done (1 resumed) · 0 failed · 2 remaining")
    assert lines[1].startswith("sweep t: 2/3 done") and lines[1].endswith(" · abc timeout in 4 s")
    assert "1 failed · 0 remaining" in lines[2] and lines[2].endswith("def FAILED")
    term = _Stream(tty=True)
    p = RunsProgress("sweep t", 2, stream=term, redraw_s=0.0)
    p.start()
    p.tick()
    p.finished(ok=True, duration_s=1.0, note="not shown on a terminal")
    p.close()
    text = term.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n") and text.count("\r") == 4
    assert "not shown" not in text and "1/2 done" in text and text.rstrip().endswith("ETA 0:00:01")
    quiet = RunsProgress("sweep t", 2, stream=None)
    quiet.start(), quiet.finished(ok=True), quiet.close()  # no stream, no output, no error
    assert quiet.done == 1


def _instant_job(spec: dict) -> dict:
    """A stand-in for `execute_run` (module level: the local pool pickles it by name)."""
    return {**spec, "status": "ok", "summary": {"end_reason": "timeout"}, "duration_s": 0.5,
            "behaviour": MISSION_BEHAVIOUR}


def test_sweep_progress_off_a_terminal_names_each_run(tmp_path: Path) -> None:
    log = _Stream(tty=False)
    outcome = run_sweep(_exp(TINY), out=tmp_path / "o", jobs=1, max_runs=2, stream=log,
                        job=_instant_job)
    assert outcome.ran == 2
    lines = log.getvalue().splitlines()
    ids = [r.run_id for r in expand_runs(_exp(TINY), limit=2)]
    assert len(lines) == 3 and "\r" not in log.getvalue()
    assert lines[1].startswith("sweep tiny: 1/2 done")
    assert lines[2].startswith("sweep tiny: 2/2 done · 0 failed · 0 remaining")
    # each line names the run that just ended (in the order they end: not always the submission's)
    named = {line.rsplit(" · ", 1)[1] for line in lines[1:]}
    assert named == {f"{i} timeout in 0 s" for i in ids}


# -- the command ----------------------------------------------------------------------------------
def test_unknown_strategy_and_missing_dask_are_user_errors(tmp_path: Path, monkeypatch) -> None:
    exp = _exp('name = "x"\nseeds = [0]\n[grid]\nstrategy = ["mada", "no_such_strategy"]\n')
    with pytest.raises(ConfigError, match="strategy no_such_strategy not available"):
        run_sweep(exp, out=tmp_path / "o", stream=None)
    assert not (tmp_path / "o").exists()
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ConfigError, match=r"pip install 'dask\[distributed\]'"):
        run_sweep(_exp(TINY), out=tmp_path / "o", executor="dask", scheduler="tcp://x:1", stream=None)


def test_cli_bad_experiment_exits_2(tmp_path: Path, capsys) -> None:
    from services.commands.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nseeds = [0]\n[grid]\no_th = []\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "grid list 'o_th' is empty" in err and err.count("\n") == 1


def test_tiny_sweep_writes_everything_and_resumes(tmp_path: Path) -> None:
    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "out"
    outcome = run_sweep(tmp_path / "tiny.toml", out=out, jobs=2, stream=None)
    assert (outcome.total, outcome.ran, outcome.failed, outcome.interrupted) == (4, 4, 0, False)
    lines = (out / "runs.jsonl").read_bytes().splitlines()
    recs = [json.loads(x) for x in lines]
    assert len(recs) == 4 and all(r["status"] == "ok" for r in recs)
    assert all(r["summary"]["mission_id"] == r["run_id"] for r in recs)
    assert all(r["behaviour"] == MISSION_BEHAVIOUR for r in recs)  # which code's missions these are
    assert sorted(r["summary"]["obstacles"] for r in recs) == [2, 2, 4, 4]
    rows = list(csv.DictReader((out / "results.csv").read_text().splitlines()))
    assert len(rows) == 4 and {"planning_ms.p50", "planning_ms.p95", "grid.obstacles"} <= set(rows[0])
    assert (out / "plots" / "by_obstacles.png").read_bytes()[:4] == b"\x89PNG"
    report = (out / "report.md").read_text()
    assert "Runs: 4 planned, 4 finished, 0 failed, 0 missing." in report
    assert "Nobody collides in five seconds. (Fig. 24)" in report
    before = (out / "runs.jsonl").read_bytes()
    again = run_sweep(tmp_path / "tiny.toml", out=out, jobs=2, stream=None)
    assert (again.skipped, again.ran) == (4, 0) and (out / "runs.jsonl").read_bytes() == before
    limited = run_sweep(tmp_path / "tiny.toml", out=tmp_path / "lim", jobs=1, max_runs=1, stream=None)
    assert limited.total == 1 and len(list(csv.DictReader((tmp_path / "lim" / "results.csv").open()))) == 1


def test_interrupt_then_resume_loses_and_repeats_nothing(tmp_path: Path) -> None:
    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "out"
    runs_path = out / "runs.jsonl"
    cmd = [sys.executable, "-m", "services.commands.cli", "sweep", str(tmp_path / "tiny.toml"), "--jobs", "1",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    seen = b""
    while time.monotonic() < deadline and proc.poll() is None:
        seen = runs_path.read_bytes() if runs_path.exists() else b""
        if seen.count(b"\n") >= 1:
            break
        time.sleep(0.05)  # polling interval of a condition with a deadline, not synchronisation
    assert seen.count(b"\n") >= 1, "no run finished within 60 s"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    after = runs_path.read_bytes()
    if proc.returncode == 130:
        assert b"interrupted" in err and not (out / "report.md").exists()
    else:  # the sweep finished before the signal arrived
        assert proc.returncode == 0
    assert after.startswith(seen) and after.endswith(b"\n")
    runs_path.write_bytes(after + b'{"run_id": "cut-off-by-a-kill", "status": "ok", "summ')  # a torn write
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()[-500:]
    final = runs_path.read_bytes()
    assert final.startswith(after)  # the runs done before the interrupt were not rerun
    ids = [json.loads(x)["run_id"] for x in final.splitlines()]
    planned = [r.run_id for r in expand_runs(load_experiment(tmp_path / "tiny.toml"))]
    assert sorted(ids) == sorted(planned)  # every run exactly once, the torn line gone
    assert len(list(csv.DictReader((out / "results.csv").open()))) == 4


def test_dask_executor_on_a_local_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    (tmp_path / "tiny.toml").write_text(TINY)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        outcome = run_sweep(tmp_path / "tiny.toml", out=tmp_path / "out", executor="dask",
                            scheduler=cluster.scheduler_address, max_runs=2, stream=None)
    assert (outcome.ran, outcome.failed) == (2, 0)
    recs = parse_runs((tmp_path / "out" / "runs.jsonl").read_bytes()).records
    assert len(recs) == 2 and all(r["summary"]["mission_time_s"] == 5.0 for r in recs.values())


def test_huge_grids_are_bounded_and_expanded_lazily() -> None:
    """Issue 18 row 14: seeds count 10^8 was a MemoryError; a 10^6-run grid with --max-runs 1 hung
    while every run was expanded first."""
    with pytest.raises(ConfigError, match="more than 100000"):
        _exp('name = "x"\nseeds = { start = 0, count = 100000000 }\n[base]\nmap = "small"\n')
    huge = _exp('name = "x"\nseeds = { start = 0, count = 100000 }\n[base]\nmap = "small"\n'
                '[grid]\no_th = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]\n')
    with pytest.raises(ConfigError, match="1000000 runs, more than 100000"):
        expand_runs(huge, presets=_lookup)
    t0 = time.monotonic()
    first = expand_runs(huge, presets=_lookup, limit=1)
    assert len(first) == 1 and first[0].seed == 0 and time.monotonic() - t0 < 1.0


def _counting_job(ran_dir: str, spec: dict) -> dict:
    """`_instant_job` that leaves a file per run it ran in ``ran_dir`` (module level: pickled by name;
    the folder is bound with functools.partial, not the environment: a forkserver started by an
    earlier test would not see it)."""
    marker = Path(ran_dir) / spec["run_id"]
    marker.write_text("ran")
    return _instant_job(spec)


def test_reuse_takes_the_runs_another_sweep_holds_and_runs_only_the_rest(tmp_path: Path) -> None:
    ran = tmp_path / "ran"
    ran.mkdir()
    counting = functools.partial(_counting_job, str(ran))
    first = run_sweep(_exp(TINY), out=tmp_path / "a", jobs=1, stream=None, job=counting)
    assert first.ran == 4
    # another experiment whose grid shares obstacles = 4 (the same missions, the same run ids)
    other = _exp(TINY.split("[[findings]]")[0].replace('name = "tiny"', 'name = "other"')
                 .replace("obstacles = [2, 4]", "obstacles = [4, 6]"))
    for f in ran.iterdir():
        f.unlink()
    second = run_sweep(other, out=tmp_path / "b", jobs=1, stream=None, job=counting,
                       reuse=(tmp_path / "a",))
    specs = expand_runs(other)
    fresh = {s.run_id for s in specs if s.params["obstacles"] == 6}
    assert second.ran == 2 and {f.name for f in ran.iterdir()} == fresh  # only the new missions ran
    records = parse_runs((tmp_path / "b" / "runs.jsonl").read_bytes()).records
    assert set(records) == {s.run_id for s in specs}  # and the report has all four
    borrowed = [r for r in records.values() if "reused_from" in r]
    assert len(borrowed) == 2 and all(r["params"] == {"obstacles": 4} for r in borrowed)
    assert (tmp_path / "b" / "results.csv").read_text().count("\n") == 5  # header + 4 rows
    with pytest.raises(ConfigError, match=r"--reuse .*cannot read"):
        run_sweep(other, out=tmp_path / "c", jobs=1, stream=None, job=counting,
                  reuse=(tmp_path / "nowhere",))


def _relabel(path: Path, label: str | None) -> None:
    """Rewrite a runs.jsonl as if another code (``label``; None: before labels) had made its runs."""
    recs = [json.loads(x) for x in path.read_bytes().splitlines()]
    for r in recs:
        r.pop("behaviour", None)
        if label is not None:
            r["behaviour"] = label
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))


@pytest.mark.parametrize("label", ["tour-v1", None])
def test_runs_of_other_missions_are_neither_reused_nor_resumed(tmp_path: Path, label) -> None:
    ran = tmp_path / "ran"
    ran.mkdir()
    counting = functools.partial(_counting_job, str(ran))
    run_sweep(_exp(TINY), out=tmp_path / "a", jobs=1, stream=None, job=counting)
    _relabel(tmp_path / "a" / "runs.jsonl", label)  # the same configs, another code's missions
    for f in ran.iterdir():
        f.unlink()
    log = _Stream(tty=False)
    second = run_sweep(_exp(TINY), out=tmp_path / "b", jobs=1, stream=log, job=counting,
                       reuse=(tmp_path / "a",))
    assert second.ran == 4 and len(list(ran.iterdir())) == 4  # every mission ran again
    said = "4 with no label" if label is None else "4 'tour-v1'"
    assert f"--reuse left out runs of other missions ({said};" in log.getvalue()
    records = parse_runs((tmp_path / "b" / "runs.jsonl").read_bytes()).records
    assert all(r["behaviour"] == MISSION_BEHAVIOUR and "reused_from" not in r for r in records.values())
    # a rerun into the old folder would add this code's missions to another code's: refused, unchanged
    before = (tmp_path / "a" / "runs.jsonl").read_bytes()
    with pytest.raises(ConfigError, match=r"holds runs of other missions than this code.s .*new --out"):
        run_sweep(_exp(TINY), out=tmp_path / "a", jobs=1, stream=None, job=counting)
    assert (tmp_path / "a" / "runs.jsonl").read_bytes() == before
