"""`mada bench`: planning-cycle, offline and whole-mission timings (never asserted in tests).

Planning cycle = perception update + velocity map + goal + FMM + path extraction, measured on
the control steps where the planner (re)planned. Figures are medians over repetitions.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import time

import numpy as np

from common.mission.config import MissionConfig
from common.mission.runner import StepRecord, run_mission
from common.mission.setup import prepare_mission
from common.offline.plan import OfflineConfig, build_offline_plan


class _CycleTimes:
    def __init__(self) -> None:
        self.cycle_ms: list[float] = []
        self.step_ms: list[float] = []

    def on_setup(self, setup, mission_id) -> None:
        pass

    def on_step(self, record: StepRecord) -> None:
        total = record.perception_ms + record.planner_ms
        self.step_ms.append(total)
        if record.planner.path.replanned:
            self.cycle_ms.append(total)

    def on_end(self, summary, side) -> None:
        pass


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "system": platform.system(),
    }


def _pct(values: list[float]) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"p50": None, "p95": None, "n": 0}
    return {
        "p50": round(float(np.percentile(a, 50)), 2),
        "p95": round(float(np.percentile(a, 95)), 2),
        "n": int(a.size),
    }


def bench_offline(map_name: str, repeats: int) -> float:
    setup = prepare_mission(MissionConfig(map=map_name))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        build_offline_plan(setup.scenario.grid, robot=setup.cfg.robot, cfg=OfflineConfig())
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times), 3)


def bench_cycle(map_name: str, people: int, seconds: float, seeds: list[int]) -> dict:
    per_seed_p50, per_seed_p95, steps = [], [], []
    for seed in seeds:
        obs = _CycleTimes()
        cfg = MissionConfig(map=map_name, obstacles=people, seed=seed, max_time_s=seconds)
        run_mission(cfg, observers=(obs,))
        p = _pct(obs.cycle_ms)
        per_seed_p50.append(p["p50"] or 0.0)
        per_seed_p95.append(p["p95"] or 0.0)
        steps.append(_pct(obs.step_ms)["p50"] or 0.0)
    return {
        "p50": round(statistics.median(per_seed_p50), 2),
        "p95": round(statistics.median(per_seed_p95), 2),
        "step_p50": round(statistics.median(steps), 2),
        "seeds": seeds,
        "sim_seconds": seconds,
    }


def bench_mission(map_name: str, people: int, seeds: list[int]) -> dict:
    factors, walls = [], []
    for seed in seeds:
        cfg = MissionConfig(map=map_name, obstacles=people, seed=seed)
        setup = prepare_mission(cfg)
        t0 = time.perf_counter()
        result = run_mission(cfg, setup=setup)
        wall = time.perf_counter() - t0
        walls.append(wall)
        factors.append(result.summary["mission_time_s"] / wall)
    return {
        "realtime_factor": round(statistics.median(factors), 2),
        "wall_s": round(statistics.median(walls), 2),
        "seeds": seeds,
    }


def run_bench_command(args: argparse.Namespace) -> int:
    quick = bool(args.quick)
    repeats = 1 if quick else 3
    seeds = [0] if quick else [0, 1, 2]
    sim_seconds = 20.0 if quick else 60.0
    out: dict = {"machine": machine(), "quick": quick}
    print(f"machine: {out['machine']['cpu']} ({out['machine']['cores']} cores)")

    out["offline_s"] = {}
    for name in ("small", "large"):
        out["offline_s"][name] = bench_offline(name, repeats)
        print(f"offline {name}: {out['offline_s'][name]} s (median of {repeats})")

    out["planning_cycle_ms"] = {}
    for name, people in (("small", 25), ("large", 40)):
        out["planning_cycle_ms"][name] = bench_cycle(name, people, sim_seconds, seeds)
        c = out["planning_cycle_ms"][name]
        print(f"planning cycle {name} ({people} people): p50 {c['p50']} ms, p95 {c['p95']} ms")

    m = bench_mission("small", 25, seeds)
    out["realtime_factor"] = {"inprocess": m["realtime_factor"]}
    out["mission_wall_s"] = {"inprocess": m["wall_s"]}
    print(f"whole mission small/25 in process: {m['realtime_factor']}x real time (wall {m['wall_s']} s)")
    out["rss_mb"] = {"inprocess": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
    print(f"peak RSS in process: {out['rss_mb']['inprocess']} MB")

    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0
