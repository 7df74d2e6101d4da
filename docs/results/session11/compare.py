"""MADA on the Fig. 18 grid: three codes side by side on the same cells and seeds.

    .venv/bin/python docs/results/session11/compare.py e0de30c,a3f36c4,8cb1118 \
        docs/results/strategies/results.csv docs/results/session10/strategies5/results.csv \
        docs/results/session11/strategies-mada/results.csv

The first argument names the codes (comma-separated, one per file).

Runs are paired by (map, people, speed, seed); only the seeds every file has are compared (the
final run has seeds 0-4). Prints per cell and overall: missions, median monitored, median mission
time, ends; then every collision of the last file with who moved into whom.
"""

from __future__ import annotations

import collections
import csv
import statistics
import sys

CELL = ("map", "grid.obstacles", "obstacle_speed")
NAMES = (tuple(sys.argv[1].split(",")) if len(sys.argv) > 1 and "," in sys.argv[1]
         else ("e0de30c", "58bdaab", "final"))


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
    coll = sum(r["collided"] in ("True", "true", "1") for r in rows)
    return (f"{name:<34} {len(rows):3d}  {statistics.median(mon):6.3f}  {statistics.median(t):6.1f}  "
            f"{ends_s}  collided {100 * coll / len(rows):4.0f} %")


def main(paths: list[str]) -> int:
    if paths and "," in paths[0]:
        paths = paths[1:]
    runs = [load(p) for p in paths]
    keys = sorted(set.intersection(*(set(r) for r in runs)))
    print(f"{'cell':<34} {'n':>3}  monit.  time s  ends")
    cells = sorted({k[:3] for k in keys})
    groups = [("all", lambda k: True)]
    groups += [(m, lambda k, m=m: k[0] == m) for m in ("small", "large")]
    groups += [(" ".join(c), lambda k, c=c: k[:3] == c) for c in cells]
    for label, keep in groups:
        for name, r in zip(NAMES, runs, strict=False):
            rows = [r[k] for k in keys if keep(k)]
            if rows:
                print(line(f"{label} {name}", rows))
    last = runs[-1]
    print("\ncollisions of the last file: cell, seed, t, robot / person speed at contact (m/s), "
          "person's share of the closing speed, who moved")
    for k in keys:
        r = last[k]
        if r["collided"] in ("True", "true", "1"):
            speeds = f"{r.get('collision_robot_speed_mps', '')} / {r.get('collision_person_speed_mps', '')}"
            who = f"{r.get('collision_person_share', '')}  {r.get('collision_mover', '')}"
            print(f"  {' '.join(k[:3]):<22} seed {k[3]}  t {float(r['mission_time_s']):6.1f} s  "
                  f"{speeds}  {who}  ({r['collision_with']})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
