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
are rewritten from ``runs.jsonl``. A progress line on stderr (`services.commands.progress.RunsProgress`) shows
runs done, failed and remaining, the rate and the ETA (median run time x remaining runs / parallel
slots); redrawn on a terminal, one line per finished run elsewhere, nothing with ``--quiet``.

On a dask cluster (docs/cluster.md) every worker must run the same code as the client: each job
carries a fingerprint of the client's ``common/`` and ``services/`` sources, checked on every
worker at the start and again by the job itself (a worker that joins later), so that a stale
install fails loudly instead of adding other results to the table.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import logging
import math
import multiprocessing
import os
import signal
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from common.errors import ConfigError
from common.experiments.grid import Experiment, RunSpec, expand_runs, load_experiment
from common.experiments.results import format_csv, parse_runs, record_line, render_report, results_rows
from common.mission.behaviour import MISSION_BEHAVIOUR
from services.commands.progress import RunsProgress

RUNS_FILE = "runs.jsonl"
DASK_HINT = "the dask executor needs dask.distributed: pip install 'dask[distributed]'"


# -- the job (runs in a worker process) -----------------------------------------------------------
def execute_run(spec: dict) -> dict:
    """Run one mission of `RunSpec.to_json()`; the runs.jsonl record (never raises for a mission).

    With ``spec["code"]`` (the dask executor) a worker whose `code_fingerprint` differs does not run
    the mission: the record is a failure that says so.
    """
    t0 = time.perf_counter()
    record: dict[str, Any] = {"run_id": spec["run_id"], "status": "ok", "seed": spec["seed"],
                              "params": spec["params"], "config": spec["config"],
                              "behaviour": MISSION_BEHAVIOUR}
    expected = spec.get("code")
    if expected is not None and (mine := code_fingerprint()) != expected:
        record["status"] = "failed"
        record["error"] = (f"CodeMismatch: worker {_host()} runs mada code {mine}, the sweep's is "
                           f"{expected}; install the same checkout on every worker (docs/cluster.md)")
        record["duration_s"] = 0.0
        return record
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


def code_fingerprint() -> str:
    """12 hex digits of SHA-256 over the files of the ``common`` and ``services`` packages (path + bytes)."""
    import common
    import services

    digest = hashlib.sha256()
    for package in (common, services):
        root = Path(package.__file__).resolve().parent
        for path in sorted(root.rglob("*")):
            if "__pycache__" in path.parts or path.suffix == ".pyc" or not path.is_file():
                continue
            digest.update(f"{package.__name__}/{path.relative_to(root).as_posix()}\0".encode())
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:12]


def _host() -> str:
    import socket

    return f"{socket.gethostname()}:{os.getpid()}"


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


# distributed's client logs a lost scheduler as tracebacks at ERROR; the sweep says it in one line
_DASK_CLIENT_LOGGERS = ("distributed.client", "distributed.comm")


def _mute_dask_client_logs() -> dict[str, int]:
    """Raise the dask client's loggers to CRITICAL; returns the old levels for `_restore_levels`."""
    old = {name: logging.getLogger(name).level for name in _DASK_CLIENT_LOGGERS}
    for name in _DASK_CLIENT_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL)
    return old


def _restore_levels(old: dict[str, int]) -> None:
    for name, level in old.items():
        logging.getLogger(name).setLevel(level)


def _dask_slots(client) -> int:
    """Worker threads the cluster has now (workers may come and go during a sweep); at least 1."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # the scheduler is going away: the next wait tells
        return 1


def _check_workers(client, code: str, scheduler: str) -> None:
    """Every connected worker runs the client's code (ConfigError naming the ones that do not)."""
    try:
        theirs = client.run(code_fingerprint)
    except Exception as exc:
        raise ConfigError(f"the dask workers at {scheduler} cannot run mada's code: "
                          f"{type(exc).__name__}: {exc} (docs/cluster.md)") from None
    stale = sorted(addr for addr, fp in theirs.items() if fp != code)
    if stale:
        raise ConfigError(f"dask worker(s) {', '.join(stale)} run other mada code than this client "
                          f"({code}); install the same checkout on every worker (docs/cluster.md)")


class _SchedulerLostError(Exception):
    pass


def _check_registries(runs: Sequence[RunSpec], source: str) -> None:
    from common.follower import FOLLOWERS
    from common.planning.strategies import STRATEGIES

    for key, registry in (("strategy", STRATEGIES), ("follower", FOLLOWERS)):
        missing = sorted({str(r.config[key]) for r in runs} - set(registry))
        if missing:
            raise ConfigError(
                f"{source}: {key} {', '.join(missing)} not available (known: {', '.join(sorted(registry))})"
            )


def behaviour_of(record: dict) -> str:
    """A run record's mission-behaviour label (`common.mission.behaviour`); "no label" before labels."""
    label = record.get("behaviour")
    return label if isinstance(label, str) else "no label"


def _of_another_code(rec: dict) -> bool:
    """A finished run (status ok) whose mission another code's behaviour made."""
    return rec.get("status") == "ok" and rec.get("behaviour") != MISSION_BEHAVIOUR


def _other_behaviour(records: dict[str, dict]) -> dict[str, int]:
    """label -> how many finished runs of ``records`` another code's missions made."""
    return dict(Counter(behaviour_of(rec) for rec in records.values() if _of_another_code(rec)))


def _labels(counts: dict[str, int]) -> str:
    return ", ".join(f"{n} {label!r}" if label != "no label" else f"{n} with no label"
                     for label, n in sorted(counts.items()))


def _done_elsewhere(todo: Sequence[RunSpec], folders: Sequence[Path]) -> tuple[list[dict], dict[str, int]]:
    """The records other sweeps' runs.jsonl hold for runs of ``todo`` (status ok, the same run id,
    this code's mission behaviour), with this experiment's grid values and seed and the folder they
    came from (``reused_from``); and label -> how many were left out for another behaviour."""
    want = {spec.run_id: spec for spec in todo}
    out: list[dict] = []
    left: Counter[str] = Counter()
    for folder in folders:
        path = Path(folder) / RUNS_FILE
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ConfigError(f"--reuse {folder}: cannot read {path} ({exc.strerror or exc})") from None
        for rid, rec in parse_runs(data).records.items():
            spec = want.pop(rid, None)
            if spec is None:
                continue
            if rec.get("status") != "ok":
                want[rid] = spec  # failed there: run it here
                continue
            if _of_another_code(rec):  # the same config, another code's mission
                want[rid] = spec
                left[behaviour_of(rec)] += 1
                continue
            out.append({**rec, "params": dict(spec.params), "seed": spec.seed, "reused_from": str(folder)})
    return out, dict(left)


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
    reuse: Sequence[Path] = (),
) -> SweepOutcome:
    """Run the missions not yet in ``out/runs.jsonl``, then write results.csv, plots and report.md.

    ``reuse``: folders of other sweeps; a run whose id (the hash of its resolved mission config and
    seed: the same mission) one of them holds as done is taken from there, not run again."""
    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    if executor not in ("local", "dask"):
        raise ConfigError(f"executor must be local or dask, got {executor!r}")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, got {jobs}")
    if max_runs is not None and max_runs < 1:
        raise ConfigError(f"--max-runs must be at least 1, got {max_runs}")
    runs = expand_runs(exp, limit=max_runs)  # lazily: --max-runs 1 of a huge grid expands one
    _check_registries(runs, exp.source)
    runs_path = out / RUNS_FILE
    state = parse_runs(runs_path.read_bytes() if runs_path.exists() else b"")
    other = _other_behaviour(state.records)
    if other:  # before any cluster is reached: nothing to clean up
        raise ConfigError(
            f"{runs_path} holds runs of other missions than this code's ({_labels(other)}; this code "
            f"flies {MISSION_BEHAVIOUR!r}, common/mission/behaviour.py): give a new --out; "
            f"tools/rekey_runs.py carries runs over once re-runs show the missions are the same"
        )
    client = _dask_client(scheduler) if executor == "dask" else None
    code = code_fingerprint() if client is not None else None
    levels = _mute_dask_client_logs() if client is not None else {}
    try:
        if client is not None:
            _check_workers(client, code, str(scheduler))
        out.mkdir(parents=True, exist_ok=True)
    except BaseException:
        if client is not None:
            client.close()
        _restore_levels(levels)
        raise
    done_ids = state.done_ids()
    todo = [r for r in runs if r.run_id not in done_ids]
    borrowed, left_out = _done_elsewhere(todo, reuse)
    if left_out:  # not progress: said with --quiet too
        (stream or sys.stderr).write(
            f"sweep {exp.name}: --reuse left out runs of other missions ({_labels(left_out)}; "
            f"this code flies {MISSION_BEHAVIOUR!r}); they run here\n"
        )
    writer = _RunsWriter(runs_path, state.valid_bytes)
    for record in borrowed:
        writer.append(record)
    taken = {record["run_id"] for record in borrowed}
    todo = [r for r in todo if r.run_id not in taken]
    track_cluster = client is not None and jobs is None  # else --jobs bounds the runs in flight
    if jobs is None:
        jobs = _dask_slots(client) if client is not None else (os.cpu_count() or 1)
    progress = RunsProgress(f"sweep {exp.name}", len(runs), skipped=len(runs) - len(todo), slots=jobs,
                            stream=stream, redraw_s=1.0)
    ran = failed = 0
    interrupted = lost = False
    old_term = _install_sigterm()
    pool: cf.Executor | None = None
    try:
        progress.start()
        if todo:
            if client is not None:
                pool = client.get_executor(pure=False)
            else:
                pool = _local_pool(min(jobs, len(todo)))
            queue = list(reversed(todo))
            pending: dict[cf.Future, RunSpec] = {}
            while queue or pending:
                if track_cluster:  # a cluster's size may change: keep each worker thread fed
                    progress.slots = jobs = _dask_slots(client)
                while queue and len(pending) < 2 * jobs:
                    spec = queue.pop()
                    payload = spec.to_json() if code is None else spec.to_json() | {"code": code}
                    pending[pool.submit(job, payload)] = spec
                finished, _ = cf.wait(pending, timeout=1.0, return_when=cf.FIRST_COMPLETED)
                for fut in finished:
                    spec = pending.pop(fut)
                    if fut.cancelled():  # a dask client cancels every future when the scheduler goes
                        raise _SchedulerLostError()
                    record = _result_or_failure(fut, spec)
                    writer.append(record)
                    ran += 1
                    failed += record["status"] != "ok"
                    progress.finished(ok=record["status"] == "ok", duration_s=record.get("duration_s"),
                                      note=_note(record))
                    if isinstance(fut.exception(), BrokenProcessPool) and client is None:
                        pool.shutdown(wait=False, cancel_futures=True)
                        pool = _local_pool(min(jobs, len(todo)))
                        queue.extend(reversed(list(pending.values())))
                        pending.clear()
                        break
                if not finished:
                    progress.tick()
    except (KeyboardInterrupt, _InterruptedError):
        interrupted = True
    except _SchedulerLostError:
        interrupted = lost = True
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
        _restore_levels(levels)
    progress.close()
    if lost:
        raise ConfigError(f"lost the dask scheduler at {scheduler} after {ran} run(s); the finished ones "
                          f"are in {runs_path}: rerun the same command to resume")
    outcome = SweepOutcome(len(runs), len(runs) - len(todo), ran, failed, interrupted)
    if not interrupted:
        write_outputs(exp, runs, out)
    return outcome


def _note(record: dict) -> str:
    """The outcome of one run for a non-terminal progress line: id, status or end, wall seconds."""
    what = record.get("summary", {}).get("end_reason") if record.get("status") == "ok" else "FAILED"
    took = record.get("duration_s")
    return f"{record.get('run_id')} {what}" + (f" in {took:.0f} s" if isinstance(took, (int, float)) else "")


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
    from services.runtime.output_files import write_atomic

    records = parse_runs((out / RUNS_FILE).read_bytes()).records
    write_atomic(out / "results.csv", format_csv(results_rows(runs, records)))
    plots = write_plots(exp, runs, records, out)
    write_atomic(out / "report.md", render_report(exp, runs, records, plots=plots))  # last
    return plots


def write_plots(exp: Experiment, runs: Sequence[RunSpec], records: dict[str, dict],
                out: Path) -> dict[tuple[str, ...], str]:
    """plots/by_<keys>.png for each grouping of ``exp``; returns grouping -> path relative to ``out``."""
    from common.experiments.grid import SOCIAL_METRICS
    from common.experiments.results import collect_groups
    from services.viz.sweep_plots import key_name, sweep_figure

    one_strategy = None if "strategy" in exp.grid_keys or not runs else str(runs[0].config.get("strategy"))
    plots: dict[tuple[str, ...], str] = {}
    for keys in exp.groupings or ((),):
        groups = collect_groups(exp, runs, records, keys)
        if not groups:
            continue
        rel = f"plots/by_{'_'.join(keys) or 'all'}.png"
        head = f"{exp.figure} ({exp.name})" if exp.figure else exp.name
        by = f"grouped by {' and '.join(key_name(k).lower() for k in keys)}" if keys else "all together"
        sweep_figure(groups, out / rel, title=f"{head}: missions {by}", strategy=one_strategy)
        plots[keys] = rel
        social = f"plots/social_by_{'_'.join(keys) or 'all'}.png"  # beside it: the social metrics
        sweep_figure(groups, out / social, title=f"{head}: social metrics, missions {by}",
                     strategy=one_strategy, metrics=SOCIAL_METRICS)
    return plots


def runs_of_records(records: dict[str, dict]) -> list[RunSpec]:
    """The runs as the records in runs.jsonl describe them (their params, seed and config), in
    file order: for redrawing a sweep made by older code, whose run ids today's defaults would not
    give again."""
    from types import MappingProxyType

    return [RunSpec(rid, int(rec["seed"]), MappingProxyType(dict(rec["params"])),
                    MappingProxyType(dict(rec.get("config") or {})))
            for rid, rec in records.items() if "params" in rec and "seed" in rec]


def run_sweep_command(args: argparse.Namespace) -> int:
    out = args.out if args.out is not None else Path("out/sweeps") / Path(args.experiment).stem
    outcome = run_sweep(
        args.experiment, out=out, jobs=args.jobs, executor=args.executor, scheduler=args.scheduler,
        max_runs=args.max_runs, stream=None if getattr(args, "quiet", False) else sys.stderr,
        reuse=tuple(getattr(args, "reuse", None) or ()),
    )
    if outcome.interrupted:
        sys.stderr.write(f"mada: sweep interrupted; rerun the same command to resume ({out / RUNS_FILE})\n")
        return 130
    print(f"wrote {out}/results.csv, {out}/report.md and {out}/plots/")
    if outcome.failed:
        sys.stderr.write(f"mada: {outcome.failed} run(s) failed (see {out}/report.md); rerun to retry them\n")
        return 1
    return 0
