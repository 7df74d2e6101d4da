"""`mada sweep --executor dask` on a real multi-process cluster on loopback (issue 22).

A `dask scheduler` and two `dask worker ... --nworkers 1 --nthreads 1` processes are started from
the command line, as docs/cluster.md tells a user to, and the sweep runs as `mada sweep` would.
Checked: the same results.csv as the local executor (timing columns aside); one worker SIGKILLed
(nanny and worker: a machine lost) while it runs a mission, and the sweep still finishing with
every run exactly once in runs.jsonl; a worker running other code refused in one line.
Every wait is a condition with a deadline; every process started here is killed at the end.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from common.experiments.grid import expand_runs, load_experiment
from common.experiments.results import compare_results

distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed (extra 'dask')")

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).with_name("dask")

# Four short missions (two strategies x two seeds); 15 simulated seconds keep a mission running
# for a few wall seconds, long enough to kill the worker that runs it.
GRID = """
name = "cluster"
description = "four short missions for the dask cluster test"
seeds = [0, 1]
[base]
map = "small"
max_time_s = 15.0
[grid]
strategy = ["mada", "madp"]
"""


def _env() -> dict[str, str]:
    # the workers import this checkout's code (services.commands.sweep.execute_run) as the client does
    path = os.environ.get("PYTHONPATH")
    return dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{path}" if path else str(ROOT),
                MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(what: str, condition: Callable[[], bool], timeout_s: float, poll_s: float = 0.1) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(poll_s)  # the polling interval of a condition with a deadline


def _kill_group(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen
    workers: dict[str, subprocess.Popen]  # worker name -> the `dask worker` process (own group)
    logs: Path

    def client(self):
        return distributed.Client(self.address, timeout=30)

    def start_worker(self, name: str, env: dict[str, str] | None = None) -> subprocess.Popen:
        log = (self.logs / f"{name}.log").open("wb")
        proc = subprocess.Popen(
            [str(DASK), "worker", self.address, "--nworkers", "1", "--nthreads", "1", "--name", name,
             "--no-dashboard", "--death-timeout", "60"],
            cwd=self.logs, env=env or _env(), stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )
        self.workers[name] = proc
        return proc


def _worker_names(client) -> dict[str, str]:
    """address -> name of the workers the scheduler knows now."""
    return {addr: str(w.get("name")) for addr, w in client.scheduler_info()["workers"].items()}


def _start_cluster(logs: Path, workers: int) -> Cluster:
    """`dask scheduler` on a free loopback port and ``workers`` `dask worker`s, all registered."""
    port = _free_port()
    sched = subprocess.Popen(
        [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        cwd=logs, env=_env(), stdout=(logs / "scheduler.log").open("wb"), stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    c = Cluster(f"tcp://127.0.0.1:{port}", sched, {}, logs)
    try:
        def listening() -> bool:
            assert sched.poll() is None, (logs / "scheduler.log").read_text()[-2000:]
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0

        _wait_for("the scheduler to listen", listening, 60)
        for i in range(workers):
            c.start_worker(f"w{i + 1}")
        with c.client() as client:
            client.wait_for_workers(workers, timeout=120)
    except BaseException:
        _stop_cluster(c)
        raise
    return c


def _stop_cluster(c: Cluster) -> None:
    for proc in c.workers.values():
        _kill_group(proc)
    _kill_group(c.scheduler)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[Cluster]:
    if not DASK.is_file():
        pytest.skip(f"no dask command next to {sys.executable}")
    c = _start_cluster(tmp_path_factory.mktemp("dask"), 2)
    try:
        yield c
    finally:
        _stop_cluster(c)


@pytest.fixture(scope="module")
def grid_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "cluster.toml"
    path.write_text(GRID)
    return path


@pytest.fixture(scope="module")
def local_results(grid_file: Path, tmp_path_factory) -> str:
    out = tmp_path_factory.mktemp("local")
    done = _sweep(grid_file, out, "--jobs", "2")
    assert done.returncode == 0, done.stderr[-2000:]
    return (out / "results.csv").read_text()


def _sweep_argv(grid: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "services.commands.cli", "sweep", str(grid), "--out", str(out), *extra]


def _sweep(grid: Path, out: Path, *extra: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(_sweep_argv(grid, out, *extra), cwd=ROOT, env=_env(), capture_output=True,
                          text=True, timeout=timeout_s)


def _planned(grid: Path) -> list[str]:
    return sorted(r.run_id for r in expand_runs(load_experiment(grid)))


def _ids_in(runs_jsonl: Path) -> list[str]:
    return sorted(json.loads(line)["run_id"] for line in runs_jsonl.read_bytes().splitlines())


def test_dask_cluster_gives_the_local_results(cluster: Cluster, grid_file: Path, local_results: str,
                                              tmp_path: Path) -> None:
    done = _sweep(grid_file, tmp_path, "--executor", "dask", "--scheduler", cluster.address)
    assert done.returncode == 0, done.stderr[-2000:]
    assert compare_results(local_results, (tmp_path / "results.csv").read_text()) == []
    assert _ids_in(tmp_path / "runs.jsonl") == _planned(grid_file)
    # stderr is a pipe here: one progress line at the start and one per run, no carriage returns
    progress = [line for line in done.stderr.splitlines() if line.startswith("sweep cluster:")]
    assert len(progress) == 5 and "\r" not in done.stderr
    assert progress[-1].startswith("sweep cluster: 4/4 done · 0 failed · 0 remaining")


def test_a_worker_killed_mid_mission_loses_and_repeats_nothing(cluster: Cluster, grid_file: Path,
                                                               local_results: str, tmp_path: Path) -> None:
    proc = subprocess.Popen(_sweep_argv(grid_file, tmp_path, "--executor", "dask", "--scheduler",
                                        cluster.address),
                            cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    victim: list[str] = []
    try:
        with cluster.client() as client:
            def a_worker_runs_a_mission() -> bool:
                assert proc.poll() is None, "the sweep ended before a worker could be killed"
                names = _worker_names(client)
                busy = [names[addr] for addr, keys in client.processing().items() if keys and addr in names]
                if busy:
                    victim.append(sorted(busy)[0])
                return bool(busy)

            _wait_for("a worker to run a mission", a_worker_runs_a_mission, 120, poll_s=0.05)
            runs_before = (tmp_path / "runs.jsonl").read_bytes().count(b"\n")
            os.killpg(cluster.workers[victim[0]].pid, signal.SIGKILL)  # nanny and worker: a machine lost
            cluster.workers[victim[0]].wait(timeout=30)
            _wait_for("the scheduler to drop the killed worker",
                      lambda: victim[0] not in _worker_names(client).values(), 60)
        _out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert runs_before < 4, "every run had finished before the kill"
    assert proc.returncode == 0, err[-2000:]
    assert _ids_in(tmp_path / "runs.jsonl") == _planned(grid_file)  # each run once: none lost, none twice
    assert compare_results(local_results, (tmp_path / "results.csv").read_text()) == []
    # the cluster works on with the worker that is left; a new one can join again
    cluster.start_worker(victim[0])
    with cluster.client() as client:
        client.wait_for_workers(2, timeout=120)


def test_a_worker_with_other_code_is_refused(cluster: Cluster, grid_file: Path, tmp_path: Path) -> None:
    from services.commands.sweep import code_fingerprint

    with cluster.client() as client:
        fingerprints = set(client.run(code_fingerprint).values())
    assert fingerprints == {code_fingerprint()}  # the workers import this checkout
    stale = tmp_path / "stale"
    stale.mkdir()
    for package in ("common", "services"):  # this checkout's code with one file changed
        subprocess.run(["cp", "-r", str(ROOT / package), str(stale)], check=True)
    (stale / "services" / "commands" / "progress.py").write_text(
        (ROOT / "services" / "commands" / "progress.py").read_text() + "\n# another version\n")
    env = dict(_env(), PYTHONPATH=str(stale))
    cluster.start_worker("stale", env=env)
    try:
        with cluster.client() as client:
            client.wait_for_workers(3, timeout=120)
        done = _sweep(grid_file, tmp_path / "out", "--executor", "dask", "--scheduler", cluster.address)
        assert done.returncode == 2
        line = done.stderr.strip().splitlines()
        assert len(line) == 1 and "run other mada code than this client" in line[0], done.stderr[-2000:]
        assert not (tmp_path / "out" / "runs.jsonl").exists()
    finally:
        _kill_group(cluster.workers.pop("stale"))


def test_a_lost_scheduler_is_one_line_and_a_rerun_resumes(grid_file: Path, local_results: str,
                                                          tmp_path: Path) -> None:
    if not DASK.is_file():
        pytest.skip(f"no dask command next to {sys.executable}")
    (tmp_path / "first").mkdir()
    first = _start_cluster(tmp_path / "first", 1)
    try:
        argv = _sweep_argv(grid_file, tmp_path / "out", "--executor", "dask", "--scheduler", first.address,
                           "--max-runs", "2")  # two missions, one after the other on one worker
        proc = subprocess.Popen(argv, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        runs = tmp_path / "out" / "runs.jsonl"
        try:
            _wait_for("a first run", lambda: runs.exists() and runs.read_bytes().count(b"\n") >= 1, 180)
            os.killpg(first.scheduler.pid, signal.SIGKILL)
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    finally:
        _stop_cluster(first)
    assert proc.returncode == 2, err[-2000:]
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("mada: error: lost the dask scheduler at ")
    done_before = runs.read_bytes()
    assert done_before.endswith(b"\n") and done_before.count(b"\n") == 1
    (tmp_path / "second").mkdir()
    second = _start_cluster(tmp_path / "second", 1)  # a new scheduler: the same command resumes
    try:
        again = _sweep(grid_file, tmp_path / "out", "--executor", "dask", "--scheduler", second.address,
                       "--max-runs", "2")
    finally:
        _stop_cluster(second)
    assert again.returncode == 0, again.stderr[-2000:]
    assert runs.read_bytes().startswith(done_before)  # the run done before was not run again
    assert _ids_in(runs) == sorted(r.run_id for r in expand_runs(load_experiment(grid_file), limit=2))
    local = "\n".join(local_results.splitlines()[:3]) + "\n"  # header + the first two runs
    assert compare_results(local, (tmp_path / "out" / "results.csv").read_text()) == []
