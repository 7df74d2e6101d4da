"""Redraw a sweep's plots from its runs.jsonl, without running any mission.

    python tools/replot_sweep.py EXPERIMENT.toml SWEEP_DIR [--out PLOTS_PARENT]

The runs are taken from the records themselves (params, seed, config), so a sweep made by older
code (whose run ids today's defaults would not give again) is redrawn as it was run; the groupings,
order and figure name come from EXPERIMENT.toml. Writes PLOTS_PARENT/plots/by_<keys>.png
(default: SWEEP_DIR, replacing its plots); results.csv and report.md are not touched.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.errors import UserInputError
from common.experiments.grid import load_experiment
from common.experiments.results import parse_runs
from services.commands.sweep import RUNS_FILE, runs_of_records, write_plots


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", type=Path)
    parser.add_argument("sweep_dir", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    try:
        exp = load_experiment(args.experiment)
        data = (args.sweep_dir / RUNS_FILE).read_bytes()
    except UserInputError as exc:
        sys.stderr.write(f"replot_sweep: {exc}\n")
        return 2
    except OSError as exc:
        sys.stderr.write(f"replot_sweep: cannot read {exc.filename}: {exc.strerror}\n")
        return 2
    records = parse_runs(data).records
    runs = runs_of_records(records)
    grid_keys = set(exp.grid_keys)
    runs = [r for r in runs if grid_keys <= set(r.params)]
    if not runs:
        sys.stderr.write(f"replot_sweep: no run of {args.sweep_dir / RUNS_FILE} has the grid keys "
                         f"{sorted(grid_keys)} of {args.experiment}\n")
        return 2
    out = args.out if args.out is not None else args.sweep_dir
    for rel in write_plots(exp, runs, records, out).values():
        print(f"wrote {out / rel}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
