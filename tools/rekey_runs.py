"""Carry a sweep's runs made by an earlier commit into this code's run ids, after proving the missions
are the same.

A run id is the hash of the resolved mission config (`common.experiments.grid.run_id_of`), so a
change to how the config is written (new sections, new keys at their defaults) gives every mission a
new id although the missions themselves did not change (the pinned missions of
tests/test_speed_identity.py say whether they did). This tool matches each run of EXPERIMENT (on
this code) to the old record of the same grid point and seed in OLD/runs.jsonl, checks that every
key the old config had has the same value now, re-runs ``--verify K`` of them (spread over the grid)
on this code and requires the same summary (all but wall-clock fields), and only then writes
OUT/runs.jsonl with this code's ids, configs, mission ids and mission-behaviour label
(`common.mission.behaviour`); `mada sweep EXPERIMENT --out OUT` then makes the report and runs
whatever is missing. Runs made before the labels existed, or by a code whose label differs, are
carried into this code the same way: the re-runs are what shows that the missions did not change.

    .venv/bin/python tools/rekey_runs.py experiments/x.toml OLD_DIR OUT_DIR --verify 3
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common.experiments import expand_runs, load_experiment
from common.experiments.results import parse_runs
from common.mission.behaviour import MISSION_BEHAVIOUR
from common.mission.config import MissionConfig
from common.mission.runner import run_mission

CLOCK_FIELDS = ("mission_id", "wall_time_s", "realtime_factor", "planning_ms", "offline_s")


def _key(params: dict, seed: int) -> str:
    return json.dumps({"params": params, "seed": seed}, sort_keys=True)


def _same_mission(old: dict, new: dict) -> list[str]:
    """Keys of the old config whose value differs in the new one (nested sections flattened)."""
    out = []
    for k, v in old.items():
        if k not in new:
            out.append(f"{k} (gone)")
        elif isinstance(v, dict) and isinstance(new[k], dict):
            out += [f"{k}.{d}" for d in _same_mission(v, new[k])]
        elif v != new[k]:
            out.append(f"{k}: {v!r} -> {new[k]!r}")
    return out


def _mission_part(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in CLOCK_FIELDS}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rekey_runs", description=__doc__.splitlines()[0])
    ap.add_argument("experiment")
    ap.add_argument("old", type=Path, help="folder of the earlier sweep (its runs.jsonl)")
    ap.add_argument("out", type=Path, help="folder for this code's runs.jsonl (must not hold one)")
    ap.add_argument("--verify", type=int, default=3, metavar="K", help="runs re-run and compared (>= 1)")
    args = ap.parse_args(argv)
    if args.verify < 1:
        print("rekey_runs: --verify must be at least 1", file=sys.stderr)
        return 2
    if (args.out / "runs.jsonl").exists():
        print(f"rekey_runs: {args.out / 'runs.jsonl'} exists; give an empty folder", file=sys.stderr)
        return 2
    exp = load_experiment(args.experiment)
    old = {}
    for rec in parse_runs((args.old / "runs.jsonl").read_bytes()).records.values():
        if rec.get("status") == "ok":
            old[_key(rec["params"], rec["seed"])] = rec
    matched = []
    for spec in expand_runs(exp):
        rec = old.get(_key(dict(spec.params), spec.seed))
        if rec is None:
            continue
        diff = _same_mission(rec["config"], dict(spec.config))
        if diff:
            print(f"rekey_runs: {spec.params} seed {spec.seed}: the config changed ({'; '.join(diff)})",
                  file=sys.stderr)
            return 1
        matched.append((spec, rec))
    if not matched:
        print("rekey_runs: no run of the old folder is a run of this experiment", file=sys.stderr)
        return 1
    step = max(1, len(matched) // args.verify)
    for spec, rec in matched[::step][: args.verify]:
        got = run_mission(MissionConfig.from_dict(dict(spec.config)), mission_id=spec.run_id).summary
        a, b = _mission_part(rec["summary"]), _mission_part(json.loads(json.dumps(got)))
        if a != b:
            bad = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            print(f"rekey_runs: {spec.params} seed {spec.seed} differs on this code: {', '.join(bad)}",
                  file=sys.stderr)
            return 1
        print(f"verified {dict(spec.params)} seed {spec.seed}: the same mission "
              f"({b['end_reason']}, {b['monitored_ratio']}, {b['mission_time_s']} s)")
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "runs.jsonl", "w") as f:
        for spec, rec in matched:
            new = dict(rec, run_id=spec.run_id, config=dict(spec.config), behaviour=MISSION_BEHAVIOUR,
                       summary=dict(rec["summary"], mission_id=spec.run_id))
            f.write(json.dumps(new, separators=(",", ":")) + "\n")
    print(f"wrote {len(matched)} runs to {args.out / 'runs.jsonl'} (of {len(old)} in {args.old})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
