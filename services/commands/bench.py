"""`mada bench`: planning-cycle, offline, whole-mission, memory and map-size timings.

Figures measure this machine and are never asserted in tests (`tests/test_bench.py` only checks the
JSON's keys and types). What is measured:

- ``planning_cycle_ms.<map>``: perception update + planner update (velocity map of eq. (6), the
  high-level goal of Sec. 7.1, the FMM path of Sec. 7.2.2) on the control steps where the planner
  (re)planned, from `common.mission.runner.StepRecord`; p50 / p95 per seed, then the median over seeds;
  ``large_fmm_corridor``: the same on ``large`` with the approximate FMM corridor (`--fmm-corridor`).
- ``offline_s.<map>``: the offline planner of Sec. 6 (`build_offline_plan`), median of repetitions.
- ``realtime_factor.inprocess``: simulated / wall time of `run_mission` on ``small`` with 25 people;
  ``realtime_factor.distributed``: the same mission and seed through `mada up` (four service processes
  over Zenoh in lockstep), wall time from the simulator's summary; ``mission_wall_s`` has both walls
  and their ratio distributed / in-process on the same seed (the first).
- ``rss_mb.<service>``: peak resident memory (``VmHWM`` of ``/proc/<pid>/status``, polled while the
  processes run) of each process of a `mada up` run on ``large``.
- ``scaling``: the ``large`` map resampled at 0.1, 0.05 and 0.025 m (`resample_grid`), each with the
  offline time and the planning cycle of a short mission from the same start.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import skfmm

from common.grid import GridMap
from common.maps.scenario import Scenario
from common.mission.config import MissionConfig
from common.mission.runner import StepRecord, run_mission
from common.mission.setup import MissionSetup, prepare_mission, resolve_config, setup_from_grid
from common.offline.plan import OfflineConfig, build_offline_plan

SERVICE_NAMES = ("simulator", "perception", "planner", "follower")


class _CycleTimes:
    """Observer: perception + planner time of every step, and of the steps that replanned."""

    def __init__(self) -> None:
        self.cycle_ms: list[float] = []
        self.step_ms: list[float] = []
        self.perception_ms: list[float] = []
        self.planner_ms: list[float] = []

    def on_setup(self, setup, mission_id) -> None:
        pass

    def on_step(self, record: StepRecord) -> None:
        total = record.perception_ms + record.planner_ms
        self.step_ms.append(total)
        if record.planner.path.replanned:
            self.cycle_ms.append(total)
            self.perception_ms.append(record.perception_ms)
            self.planner_ms.append(record.planner_ms)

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
    try:
        load = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = None
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "system": platform.system(),
        "loadavg_at_start": load,  # other jobs on the machine inflate every figure
    }


def host_probe(repeats: int = 5) -> dict:
    """Milliseconds (median of ``repeats``) of three fixed workloads that do not depend on this
    project's code: a Python loop, numpy arithmetic, a scikit-fmm travel time. This VM's speed
    drifts with its host by 30 % within hours, so a figure means little without the probe taken
    beside it; two runs compare as their walls over their probes."""
    rng = np.random.default_rng(0)
    a = rng.random(1_000_000)
    phi = np.ones((400, 400))
    phi[200, 200] = -1.0
    speed = 0.5 + rng.random((400, 400))

    def python_loop() -> None:
        x = 0
        for i in range(300_000):
            x += i * i

    def numpy_ops() -> None:
        b = a
        for _ in range(10):
            b = np.sqrt(b * b + 1.0) - 0.5

    def fmm() -> None:
        skfmm.travel_time(phi, speed, dx=0.05)

    out = {}
    for name, fn in (("python_loop", python_loop), ("numpy", numpy_ops), ("fmm", fmm)):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append((time.perf_counter() - t0) * 1e3)
        out[name] = round(statistics.median(times), 2)
    return out


def _pct(values: list[float]) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"p50": None, "p95": None, "n": 0}
    return {
        "p50": round(float(np.percentile(a, 50)), 2),
        "p95": round(float(np.percentile(a, 95)), 2),
        "n": int(a.size),
    }


def _median(values: list[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return round(statistics.median(v), 2) if v else None


# -- resampled maps (growth with map size) ------------------------------------------------------

def resample_grid(grid: GridMap, resolution_m: float) -> GridMap:
    """``grid`` at another cell size, same origin and yaw (the world extent is kept, up to a cell).

    Coarser (an integer factor k of the cell size): conservative, a new cell is free only when all
    the k x k cells it covers are free and occupied when any of them is (the rest unknown; the map is
    padded with unknown to a multiple of k). Finer (1 / k): nearest neighbour, each cell split in
    k x k. Factors must be integers (or their inverses) within 1e-6.
    """
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution_m!r}")
    ratio = resolution_m / grid.resolution_m
    name = f"{grid.name}@{resolution_m:g}m"
    if abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1:
        k = round(ratio)
        if k == 1:
            return GridMap(name, grid.free, grid.occupied, grid.resolution_m, grid.origin_xy_m,
                           grid.origin_yaw_rad)
        h, w = grid.shape
        hk, wk = -(-h // k), -(-w // k)
        free = np.zeros((hk * k, wk * k), dtype=bool)
        occ = np.zeros((hk * k, wk * k), dtype=bool)
        free[:h, :w] = grid.free
        occ[:h, :w] = grid.occupied
        free_c = free.reshape(hk, k, wk, k).all(axis=(1, 3))
        occ_c = occ.reshape(hk, k, wk, k).any(axis=(1, 3))
        occ_c &= ~free_c
        return GridMap(name, free_c, occ_c, float(resolution_m), grid.origin_xy_m, grid.origin_yaw_rad)
    inv = 1.0 / ratio
    if abs(inv - round(inv)) < 1e-6 and round(inv) >= 2:
        k = round(inv)
        free = np.repeat(np.repeat(grid.free, k, axis=0), k, axis=1)
        occ = np.repeat(np.repeat(grid.occupied, k, axis=0), k, axis=1)
        return GridMap(name, free, occ, float(resolution_m), grid.origin_xy_m, grid.origin_yaw_rad)
    raise ValueError(
        f"resolution {resolution_m} m is not an integer multiple or fraction of {grid.resolution_m} m"
    )


def resampled_setup(cfg: MissionConfig, resolution_m: float) -> MissionSetup:
    """The mission set-up of ``cfg`` (its scenario: start, people regions, r_v) on the resampled map."""
    resolved, scenario = resolve_config(cfg)
    grid = resample_grid(scenario.grid, resolution_m)
    sc = Scenario(
        name=grid.name,
        grid=grid,
        start=scenario.start,
        people_regions=scenario.people_regions,
        visibility_range_m=scenario.visibility_range_m,
        obstacle_presets=dict(scenario.obstacle_presets),
    )
    return setup_from_grid(resolved, grid, scenario=sc)


# -- measures ----------------------------------------------------------------------------------

def bench_offline(map_name: str, repeats: int) -> float:
    setup = prepare_mission(MissionConfig(map=map_name))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        build_offline_plan(setup.scenario.grid, robot=setup.cfg.robot, cfg=OfflineConfig())
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times), 3)


def _cycle_of(cfg: MissionConfig, setup: MissionSetup | None = None) -> _CycleTimes:
    obs = _CycleTimes()
    run_mission(cfg, observers=(obs,), setup=setup)
    return obs


def bench_cycle(map_name: str, people: int, seconds: float, seeds: list[int], *, fmm_corridor: bool = False
                ) -> dict:
    p50, p95, steps, per, pla = [], [], [], [], []
    for seed in seeds:
        obs = _cycle_of(MissionConfig(map=map_name, obstacles=people, seed=seed, max_time_s=seconds,
                                      fmm_corridor=fmm_corridor))
        p = _pct(obs.cycle_ms)
        p50.append(p["p50"])
        p95.append(p["p95"])
        steps.append(_pct(obs.step_ms)["p50"])
        per.append(_pct(obs.perception_ms)["p50"])
        pla.append(_pct(obs.planner_ms)["p50"])
    return {
        "p50": _median(p50),
        "p95": _median(p95),
        "step_p50": _median(steps),  # every control step, replanning or not
        "perception_p50": _median(per),  # on the replanning steps
        "planner_p50": _median(pla),
        "people": people,
        "seeds": seeds,
        "sim_seconds": seconds,
        "fmm_corridor": fmm_corridor,
    }


def bench_mission(map_name: str, people: int, seeds: list[int], seconds: float) -> dict:
    factors, walls = [], []
    for seed in seeds:
        cfg = MissionConfig(map=map_name, obstacles=people, seed=seed, max_time_s=seconds)
        setup = prepare_mission(cfg)
        t0 = time.perf_counter()
        result = run_mission(cfg, setup=setup)
        wall = time.perf_counter() - t0
        walls.append(wall)
        factors.append(result.summary["mission_time_s"] / wall)
    return {
        "realtime_factor": round(statistics.median(factors), 2),
        "wall_s": round(statistics.median(walls), 2),
        "wall_s_by_seed": {str(s): round(w, 3) for s, w in zip(seeds, walls, strict=True)},
        "seeds": seeds,
        "sim_seconds": seconds,
    }


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out += [int(c) for c in fh.read().split()]
        except OSError:
            pass
    return out


def _proc_name(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            argv = fh.read().split(b"\0")
    except OSError:
        return None
    args = [a.decode(errors="replace") for a in argv if a]
    for i, a in enumerate(args):
        if a == "-m" and i + 1 < len(args):
            mod = args[i + 1]
            if mod.startswith("services."):
                name = mod.split(".", 1)[1]
                return "launcher" if name == "cli" else name
    return None


def _vm_hwm_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class _PeakRss:
    """Polls the peak RSS (VmHWM) of a process tree, per service name, until stopped."""

    def __init__(self, root_pid: int, period_s: float = 0.2) -> None:
        self.root = root_pid
        self.period_s = period_s
        self.peak_mb: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _PeakRss:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample()
            self._stop.wait(self.period_s)

    def sample(self) -> None:
        todo, seen = [self.root], set()
        while todo:
            pid = todo.pop()
            if pid in seen:
                continue
            seen.add(pid)
            todo += _children(pid)
            name = _proc_name(pid)
            mb = _vm_hwm_mb(pid)
            if name is not None and mb is not None:
                self.peak_mb[name] = max(self.peak_mb.get(name, 0.0), mb)


def bench_distributed(map_name: str, people: int, seed: int, seconds: float, *, timeout_s: float) -> dict:
    """One `mada up` run (lockstep, no recordings): wall time, real-time factor and peak RSS per process."""
    with tempfile.TemporaryDirectory(prefix="mada-bench-") as tmp:
        out = Path(tmp) / "up"
        argv = [
            sys.executable, "-m", "services.commands.cli", "up", "--map", map_name,
            "--obstacles", str(people), "--seed", str(seed), "--max-time", str(seconds), "--no-rrd",
            "--out", str(out), "--recordings", str(Path(tmp) / "rec"), "--robot", f"bench{os.getpid()}",
            "--timeout", str(timeout_s),
        ]
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        with _PeakRss(proc.pid) as rss:
            try:
                _, err = proc.communicate(timeout=timeout_s + 60.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
        total = time.perf_counter() - t0
        summary_path = out / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    result: dict = {
        "exit_code": proc.returncode,
        "total_wall_s": round(total, 2),  # including start-up (imports, offline plan in every process)
        "rss_mb": {k: round(v, 1) for k, v in sorted(rss.peak_mb.items())},
    }
    if summary is not None:
        result["wall_s"] = summary.get("wall_time_s")
        result["realtime_factor"] = summary.get("realtime_factor")
        result["mission_time_s"] = summary.get("mission_time_s")
        result["monitored_ratio"] = summary.get("monitored_ratio")
    else:
        result["wall_s"] = result["realtime_factor"] = None
        result["error"] = (err or "")[-400:]
    return result


def bench_scaling(
    map_name: str, resolutions: tuple[float, ...], people: int, seconds: float, seed: int
) -> list:
    rows = []
    for res in resolutions:
        cfg = MissionConfig(map=map_name, obstacles=people, seed=seed, max_time_s=seconds)
        setup = resampled_setup(cfg, res)
        obs = _cycle_of(setup.cfg, setup)
        p = _pct(obs.cycle_ms)
        rows.append({
            "map": map_name,
            "resolution_m": float(res),
            "cells": int(setup.scenario.grid.free.size),
            "offline_s": round(float(setup.offline_s), 3),
            "cycle_p50_ms": p["p50"],
            "cycle_p95_ms": p["p95"],
            "replans": p["n"],
        })
    return rows


# -- command -----------------------------------------------------------------------------------

def run_bench_command(args: argparse.Namespace) -> int:
    from services.commands.cpu_latency import CpuLatencyHold
    from services.commands.progress import RunsProgress, Ticker

    # A progress line on a terminal only (stages done, elapsed, what runs now): off a terminal the
    # result line each stage prints on stdout is the progress.
    stages = 8 if args.quick else 9  # offline x2, cycle x3, mission, mada up, [memory on large,] scaling
    shown = not getattr(args, "quiet", False) and sys.stderr.isatty()
    progress = RunsProgress("bench", stages, stream=sys.stderr if shown else None, redraw_s=1.0,
                            unit="stages")
    # the same CPU idle setting for the in-process and the distributed figures (`mada up` holds it)
    with CpuLatencyHold(0) as hold, Ticker(progress):
        progress.start()
        try:
            return _run_bench(args, cpu_latency_held=hold.held, progress=progress)
        finally:
            progress.close()


class _Stages:
    """Each bench stage: what runs now on the progress line, counted done when it ends."""

    def __init__(self, progress) -> None:
        self.progress = progress
        self._t0 = 0.0

    def __call__(self, name: str) -> _Stages:
        self.progress.current = name
        return self

    def __enter__(self) -> None:
        self._t0 = time.monotonic()

    def __exit__(self, *exc) -> None:
        self.progress.current = ""
        self.progress.finished(ok=exc[0] is None, duration_s=time.monotonic() - self._t0)


def _run_bench(args: argparse.Namespace, *, cpu_latency_held: bool, progress=None) -> int:
    from services.commands.progress import RunsProgress

    progress = progress if progress is not None else RunsProgress("bench", 1)
    stage = _Stages(progress)
    quick = bool(args.quick)
    repeats = 1 if quick else 3
    seeds = [0] if quick else [0, 1, 2]
    cycle_s = 10.0 if quick else 120.0
    mission_s = 15.0 if quick else 600.0
    scaling_res = (0.1,) if quick else (0.1, 0.05, 0.025)
    scaling_s = 5.0 if quick else 60.0
    out: dict = {"machine": machine() | {"cpu_latency_0us_held": cpu_latency_held}, "quick": quick}
    out["machine"]["probe_ms_at_start"] = host_probe()
    say = progress.print_above
    say(f"machine: {out['machine']['cpu']} ({out['machine']['cores']} cores), "
        f"load {out['machine']['loadavg_at_start']}, probe {out['machine']['probe_ms_at_start']} ms")

    out["offline_s"] = {}
    for name in ("small", "large"):
        with stage(f"offline plan {name}"):
            out["offline_s"][name] = bench_offline(name, repeats)
        say(f"offline {name}: {out['offline_s'][name]} s (median of {repeats})")

    out["planning_cycle_ms"] = {}
    for name, people, corridor in (("small", 25, False), ("large", 40, False), ("large", 40, True)):
        with stage(f"planning cycle {name}{' (FMM corridor)' if corridor else ''}"):
            c = bench_cycle(name, people, cycle_s, seeds, fmm_corridor=corridor)
        key = f"{name}_fmm_corridor" if corridor else name  # the approximate option (`--fmm-corridor`)
        out["planning_cycle_ms"][key] = c
        say(f"planning cycle {key} ({people} people): p50 {c['p50']} ms, p95 {c['p95']} ms")

    with stage(f"whole mission in process ({len(seeds)} x {mission_s:.0f} s)"):
        m = bench_mission("small", 25, seeds, mission_s)
    with stage(f"whole mission with mada up ({mission_s:.0f} s)"):
        d = bench_distributed("small", 25, seeds[0], mission_s, timeout_s=600.0 if quick else 3600.0)
    if d["wall_s"] is None:
        say(f"mada up failed: {d.get('error', '')}")
    same_seed = m["wall_s_by_seed"][str(seeds[0])]  # the distributed run's seed: a pair of one mission
    ratio = round(d["wall_s"] / same_seed, 2) if d["wall_s"] and same_seed else None
    out["realtime_factor"] = {"inprocess": m["realtime_factor"], "distributed": d["realtime_factor"]}
    out["mission_wall_s"] = {
        "inprocess": m["wall_s"],
        "distributed": d["wall_s"],
        "distributed_over_inprocess": ratio,  # same seed (seeds[0]) in both
        "inprocess_same_seed": same_seed,
        "distributed_total_with_startup": d["total_wall_s"],
        "sim_seconds": mission_s,
        "people": 25,
    }
    say(f"whole mission small/25 in process: {m['realtime_factor']}x real time (wall {m['wall_s']} s); "
        f"distributed: {d['realtime_factor']}x (wall {d['wall_s']} s, ratio {ratio})")

    if quick:
        rss = d["rss_mb"]  # the quick run measures the small run's processes
        rss_map = "small"
    else:
        with stage("memory of mada up on large"):
            big = bench_distributed("large", 40, 0, 120.0, timeout_s=3600.0)
        rss, rss_map = big["rss_mb"], "large"
    out["rss_mb"] = dict(rss)
    out["rss_mb"]["map"] = rss_map
    out["rss_mb"]["bench_process"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    say(f"peak RSS per process ({rss_map}): {rss}")

    with stage("map-size scaling"):
        out["scaling"] = bench_scaling("large", scaling_res, 40, scaling_s, 0)
    for row in out["scaling"]:
        say(f"scaling {row['map']} @ {row['resolution_m']} m ({row['cells']} cells): "
            f"offline {row['offline_s']} s, cycle p50 {row['cycle_p50_ms']} ms, p95 {row['cycle_p95_ms']} ms")

    out["machine"]["probe_ms_at_end"] = host_probe()  # the host's drift during the run
    say(f"probe at the end: {out['machine']['probe_ms_at_end']} ms")

    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")
        say(f"wrote {args.out}")
    return 0


__all__ = ["SERVICE_NAMES", "bench_cycle", "bench_distributed", "bench_mission", "bench_offline",
           "bench_scaling", "host_probe", "machine", "resample_grid", "resampled_setup", "run_bench_command"]
