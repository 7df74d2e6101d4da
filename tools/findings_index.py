#!/usr/bin/env python3
"""Every finding of the paper's experiments in one table, from the sweeps' runs.

    tools/findings_index.py EXPERIMENT.toml[=RESULTS_DIR] ...

For each experiment, each of its findings is evaluated on the runs of RESULTS_DIR/runs.jsonl
(the same check `mada sweep` writes into report.md); an experiment given without a folder is
listed as not run. Prints a Markdown table (figure, finding, ours, holds, runs finished of planned,
report) for docs/results/README.md. One line on stderr and exit 2 for a missing or bad file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.errors import ConfigError
from common.experiments.grid import expand_runs, load_experiment
from common.experiments.results import (
    OUTCOME_MARKS,
    describe_outcome,
    evaluate_finding,
    markdown_cell,
    parse_runs,
)


def rows_for(toml: Path, folder: Path | None, base: Path) -> list[str]:
    exp = load_experiment(toml)
    runs = expand_runs(exp)
    records, where = {}, "not run"
    if folder is not None:
        records = parse_runs((folder / "runs.jsonl").read_bytes()).records
        rel = folder.relative_to(base).as_posix()
        where = f"[{rel}]({rel}/report.md)"
    ids = {s.run_id for s in runs}
    done = sum(1 for rid, rec in records.items() if rid in ids and rec.get("status") == "ok")
    lines = []
    for finding in exp.findings:
        if folder is None or finding.check is None:
            ours, mark = ("–", "not run") if folder is None else ("not checked", "–")
        else:
            out = evaluate_finding(finding.check, exp, runs, records)
            ours, mark = describe_outcome(finding.check, out), OUTCOME_MARKS[out.status]
        cells = (exp.figure or exp.name, markdown_cell(finding.text), markdown_cell(ours), mark,
                 f"{done} / {len(runs)}", where)
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="findings_index", description=__doc__.split("\n\n")[0])
    ap.add_argument("entries", nargs="+", metavar="EXPERIMENT.toml[=RESULTS_DIR]")
    ap.add_argument("--base", type=Path, default=Path("docs/results"), help="links relative to this folder")
    args = ap.parse_args(argv)
    out = ["| Fig. | Finding (the paper) | Ours | Holds | Runs | Report |", "|---|---|---|---|---|---|"]
    try:
        for entry in args.entries:
            toml, _, folder = entry.partition("=")
            out += rows_for(Path(toml), Path(folder) if folder else None, args.base)
    except (OSError, ConfigError, ValueError) as exc:
        print(f"findings_index: error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
