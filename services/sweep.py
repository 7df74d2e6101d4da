"""`mada sweep EXPERIMENT.toml`: run an experiment grid of missions (paper Sec. 8.2, Figs. 18-25).

    mada sweep experiments/threshold.toml --jobs 2 --out out/threshold [--max-runs K]
    mada sweep experiments/threshold.toml --executor dask --scheduler tcp://host:8786 --out ...

Every (grid point x seed) mission of the experiment (`common.experiments.grid`) runs with
`run_mission` (no .rrd) in a worker process (ProcessPoolExecutor, forkserver/spawn context, one
mission per job) or on a dask.distributed cluster. Each finished mission is appended at once to
``OUT/runs.jsonl`` (one JSON line, flushed and fsynced), so a rerun of the same command skips the
missions already there: Ctrl-C / SIGTERM stops submitting, kills the local workers and leaves the
file valid. At the end ``OUT/results.csv`` (one row per mission), ``OUT/plots/*.png`` (box plots
per varied parameter) and ``OUT/report.md`` (group statistics, the paper's findings beside ours)
are rewritten from ``runs.jsonl``. A progress line on stderr shows done/total, failures, elapsed
time and the ETA (median run time x remaining runs / jobs).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import math
import multiprocessing
import os
import signal
import statistics
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from common.errors import ConfigError
from common.experiments.grid import Experiment, RunSpec, expand_runs, load_experiment
from common.experiments.results import format_csv, parse_runs, record_line, render_report, results_rows

RUNS_FILE = "runs.jsonl"
DASK_HINT = "the dask executor needs dask.distributed: pip install 'dask[distributed]'"


# -- the job (runs in a worker process) -----------------------------------------------------------
def execute_run(spec: dict) -> dict:
    """Run one mission of `RunSpec.to_json()`; the runs.jsonl record (never raises for a mission)."""
    t0 = time.perf_counter()
    record: dict[str, Any] = {"run_id": spec["run_id"], "status": "ok", "seed": spec["seed"],
                              "params": spec["params"], "config": spec["config"]}
    try:
        from common.mission.config import MissionConfig
        from common.mission.runner import run_mission

        result = run_mission(MissionConfig.from_dict(spec["config"]), mission_id=spec["run_id"])
        record["summary"] = _json_safe(result.summary)
    except Exception as exc:
        record["status"] = "failed"
        tail = traceback.format_exc(limit=-3)
        record["error"] = f"{tail}\n{type(exc).__name__}: {exc}"
    record["duration_s"] = round(time.perf_counter() - t0, 3)
    return record


def _worker_init() -> None:
    """Local workers leave Ctrl-C to the parent, which kills them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return _json_safe(value.item())
    return value


# -- progress -------------------------------------------------------------------------------------
def _hms(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def format_progress(
    *, name: str, done: int, total: int, failed: int, skipped: int, elapsed_s: float,
    durations_s: Sequence[float], jobs: int,
) -> str:
    """One progress line: done/total, failures, elapsed, ETA = median run time x remaining / jobs."""
    remaining = total - done
    if remaining == 0:
        eta = "0:00:00"
    elif durations_s:
        eta = _hms(statistics.median(durations_s) * math.ceil(remaining / max(jobs, 1)))
    else:
        eta = "?"
    skip = f" ({skipped} resumed)" if skipped else ""
    return f"sweep {name}: {done}/{total} done{skip}, {failed} failed, elapsed {_hms(elapsed_s)}, ETA {eta}"


class _Progress:
    def __init__(self, stream: TextIO | None, name: str, total: int, skipped: int, jobs: int) -> None:
        self.stream, self.name, self.total, self.skipped, self.jobs = stream, name, total, skipped, jobs
        self.done, self.failed, self.durations = skipped, 0, []
        self.t0 = time.monotonic()
        self._width = 0

    def finished(self, record: dict) -> None:
        self.done += 1
        self.failed += record.get("status") != "ok"
        if record.get("duration_s") is not None:
            self.durations.append(float(record["duration_s"]))
        self.show()

    def show(self, end: str = "") -> None:
        if self.stream is None:
            return
        line = format_progress(
            name=self.name, done=self.done, total=self.total, failed=self.failed, skipped=self.skipped,
            elapsed_s=time.monotonic() - self.t0, durations_s=self.durations, jobs=self.jobs,
        )
        self._width = max(self._width, len(line))
        self.stream.write("\r" + line.ljust(self._width) + end)
        self.stream.flush()


# -- runs.jsonl -----------------------------------------------------------------------------------
class _RunsWriter:
    """Appends records to runs.jsonl: one os.write per line, then fsync."""

    def __init__(self, path: Path, valid_bytes: int) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        if os.fstat(self._fd).st_size > valid_bytes:  # a partial last line from a killed run
            os.ftruncate(self._fd, valid_bytes)

    def append(self, record: dict) -> None:
        data = memoryview(record_line(record))
        while data:
            n = os.write(self._fd, data)
            data = data[n:]
        os.fsync(self._fd)

    def close(self) -> None:
        os.close(self._fd)


class _InterruptedError(Exception):
    pass


@dataclass(frozen=True)
class SweepOutcome:
    total: int  # runs of the experiment (after --max-runs)
    skipped: int  # already in runs.jsonl
    ran: int  # finished in this call
    failed: int  # of those, failed
    interrupted: bool  # stopped by Ctrl-C / SIGTERM


# -- executors ------------------------------------------------------------------------------------
def _mp_context():
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def _local_pool(workers: int) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context(), initializer=_worker_init)


def _kill_local_workers(pool: cf.ProcessPoolExecutor) -> None:
    kill = getattr(pool, "kill_workers", None)  # Python >= 3.14
    if kill is not None:
        kill()
    else:
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            if proc.is_alive():
                proc.kill()
    pool.shutdown(wait=False, cancel_futures=True)


def _dask_client(scheduler: str | None):
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(DASK_HINT) from None
    if not scheduler:
        raise ConfigError("the dask executor needs --scheduler ADDRESS (e.g. tcp://127.0.0.1:8786)")
    try:
        return Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"cannot connect to the dask scheduler at {scheduler}: {exc}") from None


def _check_registries(runs: Sequence[RunSpec], source: str) -> None:
    from common.follower import FOLLOWERS
    from common.planning.strategies import STRATEGIES

    for key, registry in (("strategy", STRATEGIES), ("follower", FOLLOWERS)):
        missing = sorted({str(r.config[key]) for r in runs} - set(registry))
        if missing:
            raise ConfigError(
                f"{source}: {key} {', '.join(missing)} not available (known: {', '.join(sorted(registry))})"
            )


# -- the sweep ------------------------------------------------------------------------------------
def run_sweep(
    experiment: str | Path | Experiment,
    *,
    out: Path,
    jobs: int | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    max_runs: int | None = None,
    stream: TextIO | None = sys.stderr,
    job: Callable[[dict], dict] = execute_run,
) -> SweepOutcome:
    """Run the missions not yet in ``out/runs.jsonl``, then write results.csv, plots and report.md."""
    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    if executor not in ("local", "dask"):
        raise ConfigError(f"executor must be local or dask, got {executor!r}")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, got {jobs}")
    if max_runs is not None and max_runs < 1:
        raise ConfigError(f"--max-runs must be at least 1, got {max_runs}")
    runs = expand_runs(exp, limit=max_runs)  # lazily: --max-runs 1 of a huge grid expands one
    _check_registries(runs, exp.source)
    client = _dask_client(scheduler) if executor == "dask" else None
    out.mkdir(parents=True, exist_ok=True)
    runs_path = out / RUNS_FILE
    state = parse_runs(runs_path.read_bytes() if runs_path.exists() else b"")
    done_ids = state.done_ids()
    todo = [r for r in runs if r.run_id not in done_ids]
    if jobs is None:
        jobs = sum(client.nthreads().values()) if client is not None else (os.cpu_count() or 1)
    progress = _Progress(stream, exp.name, len(runs), len(runs) - len(todo), jobs)
    writer = _RunsWriter(runs_path, state.valid_bytes)
    ran = failed = 0
    interrupted = False
    old_term = _install_sigterm()
    pool: cf.Executor | None = None
    try:
        progress.show()
        if todo:
            if client is not None:
                pool = client.get_executor(pure=False)
            else:
                pool = _local_pool(min(jobs, len(todo)))
            queue = list(reversed(todo))
            pending: dict[cf.Future, RunSpec] = {}
            while queue or pending:
                while queue and len(pending) < 2 * jobs:
                    spec = queue.pop()
                    pending[pool.submit(job, spec.to_json())] = spec
                finished, _ = cf.wait(pending, timeout=1.0, return_when=cf.FIRST_COMPLETED)
                for fut in finished:
                    spec = pending.pop(fut)
                    record = _result_or_failure(fut, spec)
                    writer.append(record)
                    ran += 1
                    failed += record["status"] != "ok"
                    progress.finished(record)
                    if isinstance(fut.exception(), BrokenProcessPool) and client is None:
                        pool.shutdown(wait=False, cancel_futures=True)
                        pool = _local_pool(min(jobs, len(todo)))
                        queue.extend(reversed(list(pending.values())))
                        pending.clear()
                        break
                if not finished:
                    progress.show()
    except (KeyboardInterrupt, _InterruptedError):
        interrupted = True
    finally:
        signal.signal(signal.SIGTERM, old_term)
        writer.close()
        if pool is not None:
            if isinstance(pool, cf.ProcessPoolExecutor):
                if interrupted:
                    _kill_local_workers(pool)
                else:
                    pool.shutdown(wait=True)
            else:
                pool.shutdown(wait=False)
        if client is not None:
            client.close()
    progress.show(end="\n")
    outcome = SweepOutcome(len(runs), len(runs) - len(todo), ran, failed, interrupted)
    if not interrupted:
        write_outputs(exp, runs, out)
    return outcome


def _result_or_failure(fut: cf.Future, spec: RunSpec) -> dict:
    exc = fut.exception()
    if exc is None:
        return fut.result()
    record = spec.to_json()
    record.update(status="failed", error=f"{type(exc).__name__}: {exc}", duration_s=None)
    return record


def _install_sigterm():
    def handler(signum, frame):
        raise _InterruptedError()

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave SIGTERM alone
        return signal.getsignal(signal.SIGTERM)


def write_outputs(exp: Experiment, runs: Sequence[RunSpec], out: Path) -> dict[tuple[str, ...], str]:
    """results.csv, plots/*.png and report.md from runs.jsonl; returns grouping -> plot path (relative)."""
    from common.experiments.grid import SOCIAL_METRICS
    from common.experiments.results import collect_groups
    from services.output_files import write_atomic
    from services.viz.sweep_plots import sweep_figure

    records = parse_runs((out / RUNS_FILE).read_bytes()).records
    write_atomic(out / "results.csv", format_csv(results_rows(runs, records)))
    plots: dict[tuple[str, ...], str] = {}
    for keys in exp.groupings or ((),):
        groups = collect_groups(exp, runs, records, keys)
        if not groups:
            continue
        rel = f"plots/by_{'_'.join(keys) or 'all'}.png"
        fig = f" ({exp.figure})" if exp.figure else ""
        title = f"{exp.name}{fig} by {' / '.join(keys) or 'all'}"
        sweep_figure(groups, out / rel, title=title)
        plots[keys] = rel
        social = f"plots/social_by_{'_'.join(keys) or 'all'}.png"  # beside it: the social metrics
        sweep_figure(groups, out / social, title=f"{title}: social metrics", metrics=SOCIAL_METRICS)
    write_atomic(out / "report.md", render_report(exp, runs, records, plots=plots))  # last
    return plots


def run_sweep_command(args: argparse.Namespace) -> int:
    out = args.out if args.out is not None else Path("out/sweeps") / Path(args.experiment).stem
    outcome = run_sweep(
        args.experiment, out=out, jobs=args.jobs, executor=args.executor, scheduler=args.scheduler,
        max_runs=args.max_runs, stream=None if getattr(args, "quiet", False) else sys.stderr,
    )
    if outcome.interrupted:
        sys.stderr.write(f"mada: sweep interrupted; rerun the same command to resume ({out / RUNS_FILE})\n")
        return 130
    print(f"wrote {out}/results.csv, {out}/report.md and {out}/plots/")
    if outcome.failed:
        sys.stderr.write(f"mada: {outcome.failed} run(s) failed (see {out}/report.md); rerun to retry them\n")
        return 1
    return 0
