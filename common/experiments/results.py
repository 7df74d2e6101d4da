"""Results of a sweep (paper Sec. 8.1.4 metrics, Sec. 8.2 Figs. 18-25): resume bookkeeping of
``runs.jsonl``, the flat results table, per-group statistics, findings and ``report.md``. Pure:
functions of bytes / records in, values / text out; `services/commands/sweep.py` does the files.

``runs.jsonl`` holds one JSON object per finished mission, appended as soon as it ends::

    {"run_id": "...", "status": "ok" | "failed", "seed": 3, "params": {grid key: value as written},
     "config": {resolved MissionConfig}, "duration_s": 41.2, "summary": {...} | "error": "..."}

A last line without its newline (a write cut by a kill) is ignored and cut off before the next
append; when an id appears more than once the last record wins (a failed run is retried).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from common.experiments.grid import (
    METRICS,
    PLOT_METRICS,
    SOCIAL_METRICS,
    Experiment,
    FindingCheck,
    RunSpec,
    group_label,
    matches,
)

__all__ = [
    "FindingOutcome",
    "GroupValues",
    "RunsFile",
    "collect_groups",
    "colour_key",
    "compare_results",
    "evaluate_finding",
    "flatten",
    "format_csv",
    "is_timing_column",
    "parse_runs",
    "render_report",
    "results_rows",
    "statistic",
]

PARAM_PREFIX = "grid."


# -- runs.jsonl -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunsFile:
    records: dict[str, dict]  # run id -> its last complete record, in first-seen order
    valid_bytes: int  # length of the prefix made of complete lines (cut the file here before appending)
    dropped_tail: bool  # a partial last line was ignored
    bad_lines: int  # complete lines that are not a run record (ignored)

    def done_ids(self) -> set[str]:
        """Ids whose last record is a finished mission (failed runs are retried)."""
        return {rid for rid, rec in self.records.items() if rec.get("status") == "ok"}


def parse_runs(data: bytes) -> RunsFile:
    records: dict[str, dict] = {}
    end = data.rfind(b"\n") + 1  # 0 when there is no complete line
    bad = 0
    for line in data[:end].split(b"\n")[:-1]:
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            bad += 1
            continue
        if not isinstance(rec, dict) or not isinstance(rec.get("run_id"), str):
            bad += 1
            continue
        records.pop(rec["run_id"], None)
        records[rec["run_id"]] = rec
    return RunsFile(records, end, end < len(data), bad)


def record_line(record: Mapping[str, Any]) -> bytes:
    """One runs.jsonl line (compact JSON + newline)."""
    return (json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n").encode()


# -- results table --------------------------------------------------------------------------------
def flatten(summary: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested summary -> flat columns: planning_ms -> planning_ms.p50, planning_ms.p95, ..."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def results_rows(runs: Sequence[RunSpec], records: Mapping[str, dict]) -> list[dict[str, Any]]:
    """One row per run that has a record, in run order: id, status, seed, grid.<key>, summary columns."""
    rows = []
    for spec in runs:
        rec = records.get(spec.run_id)
        if rec is None:
            continue
        row: dict[str, Any] = {"run_id": spec.run_id, "status": rec.get("status"), "seed": spec.seed}
        row.update({f"{PARAM_PREFIX}{k}": v for k, v in spec.params.items()})
        row["duration_s"] = rec.get("duration_s")
        if rec.get("status") == "ok":
            row.update(flatten(rec.get("summary", {})))
        else:
            row["error"] = rec.get("error", "")
        rows.append(row)
    return rows


def format_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_value(v) for k, v in row.items()})
    return buf.getvalue()


def _csv_value(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value


def is_timing_column(column: str) -> bool:
    """A results.csv column that measures the machine, not the mission (`TIMING_FIELDS`, duration_s).

    ``planning_ms.count`` (how many times the planner replanned) is the mission's, not a timing.
    """
    from common.mission.summary import TIMING_FIELDS

    if column == "duration_s":
        return True
    if column == "planning_ms.count":
        return False
    return any(column == f or column.startswith(f"{f}.") for f in TIMING_FIELDS)


def compare_results(a_csv: str, b_csv: str) -> list[str]:
    """Differences between two results.csv texts, timing columns aside; [] when they agree.

    Rows are matched by run_id (the order may differ); each difference is one sentence.
    """
    def rows(text: str) -> dict[str, dict[str, str]]:
        return {r["run_id"]: r for r in csv.DictReader(io.StringIO(text))}

    a, b = rows(a_csv), rows(b_csv)
    out = [f"run {rid} only in the first" for rid in a if rid not in b]
    out += [f"run {rid} only in the second" for rid in b if rid not in a]
    for rid in (r for r in a if r in b):
        columns = dict.fromkeys([*a[rid], *b[rid]])
        for col in columns:
            if is_timing_column(col):
                continue
            x, y = a[rid].get(col, ""), b[rid].get(col, "")
            if x != y:
                out.append(f"run {rid} {col}: {x!r} != {y!r}")
    return out


# -- statistics -----------------------------------------------------------------------------------
def statistic(values: np.ndarray, stat: str) -> float | None:
    """median / mean / q1 / q3 / min / max / rate of ``values`` (None when empty)."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return None
    if stat == "median":
        return float(np.median(a))
    if stat in ("mean", "rate"):
        return float(a.mean())
    if stat == "q1":
        return float(np.percentile(a, 25))
    if stat == "q3":
        return float(np.percentile(a, 75))
    if stat == "min":
        return float(a.min())
    if stat == "max":
        return float(a.max())
    raise ValueError(f"unknown statistic {stat!r}")


def metric_values(rows: Iterable[Mapping[str, Any]], metric: str) -> np.ndarray:
    """The metric over finished runs, skipping missing values (e.g. no person ever seen)."""
    return _values_and_collided(rows, metric)[0]


def _values_and_collided(rows: Iterable[Mapping[str, Any]], metric: str) -> tuple[np.ndarray, np.ndarray]:
    """`metric_values` and, aligned with them, whether each of those runs ended in a collision."""
    column = METRICS[metric].column
    kept = [r for r in rows if r.get("status") == "ok" and r.get(column) is not None]
    return (np.asarray([float(r[column]) for r in kept], dtype=np.float64),
            np.asarray([bool(r.get("collided")) for r in kept], dtype=bool))


@dataclass(frozen=True)
class GroupValues:
    keys: tuple[str, ...]  # the grouping (grid keys)
    label: str  # x-axis label, e.g. "small / dense"
    colour: str | None  # the strategy when runs are split by strategy, else None
    n_ok: int  # finished runs
    n_failed: int  # runs that raised
    values: dict[str, np.ndarray] = field(default_factory=dict)  # metric -> values (unscaled)
    collided: dict[str, np.ndarray] = field(default_factory=dict)  # metric -> bool per value: run collided
    params: Mapping[str, Any] = field(default_factory=dict)  # the group's grid values (keys -> value)


def colour_key(exp: Experiment, keys: Sequence[str]) -> str | None:
    """Runs are coloured by strategy when it is a grid key (and not already the grouping)."""
    if "strategy" in exp.grid_keys and tuple(keys) != ("strategy",):
        return "strategy"
    return None


def collect_groups(
    exp: Experiment, runs: Sequence[RunSpec], records: Mapping[str, dict], keys: Sequence[str]
) -> list[GroupValues]:
    """Per group of ``keys`` (grid order), split by strategy when coloured, the metric values."""
    keys = tuple(keys)
    split = colour_key(exp, keys)
    grid = dict(exp.grid)
    rows = {r["run_id"]: r for r in results_rows(runs, records)}
    buckets: dict[tuple[str, str | None], list[dict]] = {}
    order: list[tuple[int, ...]] = []
    for spec in runs:
        if spec.run_id not in rows:
            continue
        label = group_label(spec.params, keys)
        colour = None if split is None or split in keys else str(spec.params[split])
        bucket = (label, colour)
        if bucket not in buckets:
            buckets[bucket] = []
            rank = [_index(grid[k], spec.params[k]) for k in keys]
            if colour is not None:
                rank.append(_index(grid[split], spec.params[split]))
            order.append((*rank, len(order)))
        buckets[bucket].append(rows[spec.run_id])
    names = list(buckets)
    out = []
    for *_, i in sorted(order):
        label, colour = names[i]
        members = buckets[names[i]]
        ok = sum(r.get("status") == "ok" for r in members)
        pairs = {m: _values_and_collided(members, m) for m in METRICS}
        params = {k: members[0][f"{PARAM_PREFIX}{k}"] for k in keys}
        values = {m: v for m, (v, _) in pairs.items()}
        collided = {m: c for m, (_, c) in pairs.items()}
        out.append(GroupValues(keys, label, colour, ok, len(members) - ok, values, collided, params))
    return out


def _index(values: Sequence[Any], value: Any) -> int:
    for i, v in enumerate(values):
        if matches({"k": value}, {"k": (v,)}):
            return i
    return len(values)


# -- findings -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FindingOutcome:
    status: str  # "holds" | "fails" | "n/a" (a side has no finished run)
    lhs: float | None  # the statistic on the left side (metric unit)
    rhs: float | None  # the statistic on the right side (or the constant), before the factor
    n_lhs: int  # runs on the left
    n_rhs: int  # runs on the right (0 for a constant)
    bound: float | None = None  # what lhs is compared with: rhs × the check's factor


def evaluate_finding(
    check: FindingCheck, exp: Experiment, runs: Sequence[RunSpec], records: Mapping[str, dict]
) -> FindingOutcome:
    rows = results_rows(runs, records)
    params = {s.run_id: s.params for s in runs}

    def side(selector) -> tuple[float | None, int]:
        chosen = [r for r in rows if matches(params[r["run_id"]], selector, exp.base)]
        vals = metric_values(chosen, check.metric)
        return statistic(vals, check.stat), int(vals.size)

    lhs, n_lhs = side(check.lhs)
    if isinstance(check.rhs, Mapping):
        rhs, n_rhs = side(check.rhs)
    else:
        rhs, n_rhs = float(check.rhs), 0
    if lhs is None or rhs is None:
        return FindingOutcome("n/a", lhs, rhs, n_lhs, n_rhs)
    bound = rhs * check.factor
    tol = check.tolerance
    holds = {
        ">=": lhs >= bound - tol,
        ">": lhs > bound + tol,
        "<=": lhs <= bound + tol,
        "<": lhs < bound - tol,
        "==": abs(lhs - bound) <= tol,
    }[check.op]
    return FindingOutcome("holds" if holds else "fails", lhs, rhs, n_lhs, n_rhs, bound)


def _describe_selector(selector: Mapping[str, tuple] | float) -> str:
    if not isinstance(selector, Mapping):
        return f"{selector:g}"
    if not selector:
        return "all runs"
    return ", ".join(f"{k}={'|'.join(str(v) for v in vals)}" for k, vals in selector.items())


def _fmt_metric(metric: str, value: float | None) -> str:
    if value is None:
        return "–"
    m = METRICS[metric]
    unit = " %" if m.scale == 100.0 else ""
    return f"{value * m.scale:.3g}{unit}"


# -- report ---------------------------------------------------------------------------------------
OUTCOME_MARKS = MappingProxyType({"holds": "yes", "fails": "**no**", "n/a": "n/a"})


def describe_outcome(c: FindingCheck, out: FindingOutcome) -> str:
    """The check with our figures: `median monitored_ratio: strategy=mada 85 % (n=80) >= ...`.

    Each side shows its own statistic; with a factor, the value compared follows after `=`:
    `rate collided: a 10 % (n=20) <= 0.5 × b 30 % (n=20) = 15 %`.
    """
    factor = f"{c.factor:g} × " if c.factor != 1.0 else ""
    rhs = (f"{_describe_selector(c.rhs)} {_fmt_metric(c.metric, out.rhs)} (n={out.n_rhs})"
           if isinstance(c.rhs, Mapping) else _describe_selector(c.rhs))
    bound = f" = {_fmt_metric(c.metric, out.bound)}" if c.factor != 1.0 and out.bound is not None else ""
    return (
        f"{c.stat} {c.metric}: {_describe_selector(c.lhs)} {_fmt_metric(c.metric, out.lhs)} "
        f"(n={out.n_lhs}) {c.op} {factor}{rhs}{bound}"
        + (f", tolerance {_fmt_metric(c.metric, c.tolerance)}" if c.tolerance else "")
    )


def render_report(
    exp: Experiment,
    runs: Sequence[RunSpec],
    records: Mapping[str, dict],
    *,
    plots: Mapping[tuple[str, ...], str] | None = None,
) -> str:
    """report.md: counts, the findings (paper vs ours), per grouping the plot and a statistics table."""
    plots = plots or {}
    ids = {s.run_id for s in runs}
    mine = {rid: rec for rid, rec in records.items() if rid in ids}
    ok = sum(rec.get("status") == "ok" for rec in mine.values())
    failed = len(mine) - ok
    lines = [f"# Sweep `{exp.name}`" + (f" ({exp.figure})" if exp.figure else ""), ""]
    if exp.description:
        lines += [exp.description, ""]
    lines += [
        f"Runs: {len(runs)} planned, {ok} finished, {failed} failed, {len(runs) - len(mine)} missing. "
        f"Grid: {', '.join(f'{k} = {list(v)}' for k, v in exp.grid) or 'none'}; "
        f"seeds {exp.seeds[0]}..{exp.seeds[-1]} ({len(exp.seeds)}).",
        "",
    ]
    if exp.findings:
        lines += ["## Findings", "", "| # | Paper | Ours | Holds |", "|---|---|---|---|"]
        for i, finding in enumerate(exp.findings, 1):
            paper = finding.text + (f" ({exp.figure})" if exp.figure else "")
            if finding.check is None:
                lines.append(f"| {i} | {paper} | not checked | – |")
                continue
            out = evaluate_finding(finding.check, exp, runs, records)
            ours = describe_outcome(finding.check, out)
            mark = OUTCOME_MARKS[out.status]
            lines.append(f"| {i} | {markdown_cell(paper)} | {markdown_cell(ours)} | {mark} |")
        lines.append("")
    for keys in exp.groupings or ((),):
        lines += [f"## By {' / '.join(keys) or 'all runs'}", ""]
        if keys in plots:
            lines += [f"![{' / '.join(keys)}]({plots[keys]})", ""]
        groups = collect_groups(exp, runs, records, keys)
        lines += _group_table(groups)
        lines += ["", "Social metrics (HuNavSim's personal / intimate space, time to collision):", ""]
        lines += _group_table(groups, SOCIAL_METRICS)
        lines.append("")
    lines += _collision_table(runs, records)
    fails = [(rid, rec) for rid, rec in mine.items() if rec.get("status") != "ok"]
    if fails:
        lines += ["## Failed runs", ""]
        for rid, rec in fails:
            first = (rec.get("error") or "").strip().splitlines()
            last = first[-1] if first else "?"
            lines.append(f"- `{rid}` {rec.get('params')} seed {rec.get('seed')}: {last}")
        lines.append("")
    return "\n".join(lines)


def _collision_table(runs: Sequence[RunSpec], records: Mapping[str, dict]) -> list[str]:
    """Every collision with a person: speeds at contact and who moved into whom."""
    rows = []
    for spec in runs:
        rec = records.get(spec.run_id)
        s = (rec or {}).get("summary") or {}
        if rec is None or rec.get("status") != "ok" or s.get("collision_with") != "person":
            continue
        params = ", ".join(f"{k}={v}" for k, v in spec.params.items())
        rows.append(f"| {markdown_cell(params)} | {spec.seed} | {s.get('mission_time_s')} | "
                    f"{s.get('collision_robot_speed_mps')} | {s.get('collision_person_speed_mps')} | "
                    f"{s.get('collision_person_share')} | {s.get('collision_mover')} |")
    if not rows:
        return []
    head = ["## Collisions with people", "",
            "| run | seed | time (s) | robot speed (m/s) | person speed (m/s) | person's share of the "
            "closing speed | who moved into whom |", "|---|---|---|---|---|---|---|"]
    return head + rows + [""]


def _group_table(groups: Sequence[GroupValues], metrics: Sequence[str] = PLOT_METRICS) -> list[str]:
    split = any(g.colour is not None for g in groups)
    head = ["group"] + (["strategy"] if split else []) + ["n", "failed"]
    head += [METRICS[m].label + (" (share)" if METRICS[m].rate else " median [q1, q3]") for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        cells = [g.label] + ([g.colour or ""] if split else []) + [str(g.n_ok), str(g.n_failed)]
        for m in metrics:
            vals = g.values[m] * METRICS[m].scale
            if vals.size == 0:
                cells.append("–")
            elif METRICS[m].rate:
                cells.append(f"{vals.mean():.1f} %")
            else:
                q1, med, q3 = np.percentile(vals, [25, 50, 75])
                cells.append(f"{med:.3g} [{q1:.3g}, {q3:.3g}]")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def markdown_cell(text: str) -> str:
    """A table cell: pipes escaped, one line."""
    return text.replace("|", "\\|").replace("\n", " ")
