"""MADA on the Fig. 18 grid before and after issue 16, side by side (paired by cell and seed).

    .venv/bin/python docs/results/strategies-issue16/compare.py \
        docs/results/strategies/results.csv docs/results/strategies-issue16/results.csv
"""

from __future__ import annotations

import collections
import csv
import statistics
import sys

CELL = ("map", "grid.obstacles", "obstacle_speed")


def load(path: str) -> dict[tuple, dict]:
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["strategy"] == "mada" and r["status"] == "ok"]
    return {(*(r[k] for k in CELL), int(r["seed"])): r for r in rows}


def line(name: str, rows: list[dict]) -> str:
    mon = [float(r["monitored_ratio"]) for r in rows]
    t = [float(r["mission_time_s"]) for r in rows]
    ends = collections.Counter(r["end_reason"] for r in rows)
    order = ("complete", "timeout", "collision", "stuck")
    ends_s = " ".join(f"{k[:4]} {ends.get(k, 0):2d}" for k in order)
    return f"{name:<28} {len(rows):3d}  {statistics.median(mon):6.3f}  {statistics.median(t):6.1f}  {ends_s}"


def main(before_csv: str, after_csv: str) -> int:
    before, after = load(before_csv), load(after_csv)
    keys = sorted(set(before) & set(after))
    print(f"{'cell':<28} {'n':>3}  {'monit.':>6}  {'time s':>6}  ends")
    groups = [("all", keys)]
    groups += [(" ".join(c), [k for k in keys if k[:3] == c]) for c in sorted({k[:3] for k in keys})]
    groups += [(mp, [k for k in keys if k[0] == mp]) for mp in ("small", "large")]
    for label, ks in groups:
        if not ks:
            continue
        print(line(f"{label} before", [before[k] for k in ks]))
        print(line(f"{label} after", [after[k] for k in ks]))
    changed = sum(before[k]["end_reason"] != after[k]["end_reason"] for k in keys)
    both = sum(before[k]["collided"] == "True" and after[k]["collided"] == "True" for k in keys)
    new = sum(before[k]["collided"] != "True" and after[k]["collided"] == "True" for k in keys)
    gone = sum(before[k]["collided"] == "True" and after[k]["collided"] != "True" for k in keys)
    print(f"paired missions {len(keys)}: end reason changed in {changed}; collisions in both {both}, "
          f"only after {new}, only before {gone}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
