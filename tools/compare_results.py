"""Compare two sweeps' results.csv, timing columns aside (duration_s, wall_time_s, offline_s,
realtime_factor, planning_ms.p50/p95/max): the same missions must give the same results whichever
executor ran them (local processes, a dask cluster).

    python tools/compare_results.py OUT_LOCAL/results.csv OUT_DASK/results.csv

Prints "same: N runs, M columns compared" and exits 0, or one line per difference and exits 1;
an unreadable file is one error line and exit 2.
"""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.experiments.results import compare_results, is_timing_column


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        sys.stderr.write("usage: python tools/compare_results.py A/results.csv B/results.csv\n")
        return 2
    try:
        a, b = (Path(p).read_text() for p in argv)
    except OSError as exc:
        sys.stderr.write(f"compare_results: cannot read {exc.filename}: {exc.strerror}\n")
        return 2
    diffs = compare_results(a, b)
    for line in diffs:
        print(line)
    if diffs:
        return 1
    header = next(csv.reader(io.StringIO(a)), [])
    n = sum(1 for _ in csv.DictReader(io.StringIO(a)))
    kept = [c for c in header if not is_timing_column(c)]
    print(f"same: {n} runs, {len(kept)} columns compared ({len(header) - len(kept)} timing columns ignored)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
