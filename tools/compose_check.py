"""`make compose-check`: the real docker-compose.yml end to end, as a user runs it.

In a fresh copy of the tracked files (``git ls-files``: what a clone has, so no secrets, outputs or
state of the working tree), it runs ``make secrets`` and then twice
``docker compose up --build --exit-code-from simulator`` with a short mission
(``MADA_MAX_TIME``, default 40 simulated seconds here), and checks after each run:

- the exit code is 0 and ``out/compose/summary.json`` names a mission that ended
  (complete, timeout, collision or stuck);
- ``recordings/<mission_id>/`` holds the four recordings (simulator, perception, planner,
  follower ``.rrd``), non-empty and owned by the user running the check;
- the second run is a new mission: another mission id, no "resumed from step" in its logs.

Where Docker (with the Compose v2 plugin) does not run, it says so in one line and exits 1.
Standard library only: it runs with any python3.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SERVICES = ("simulator", "perception", "planner", "follower")
ENDED = ("complete", "timeout", "collision", "stuck")
PROJECT = "mada-compose-check"  # not the user's `mada` project: its containers are left alone


def say(text: str) -> None:
    print(f"compose-check: {text}", flush=True)


def docker_missing() -> str | None:
    if shutil.which("docker") is None:
        return "docker is not installed"
    info = subprocess.run(["docker", "info"], capture_output=True, text=True, check=False)
    if info.returncode != 0:
        return "the docker daemon does not answer (`docker info` failed)"
    comp = subprocess.run(["docker", "compose", "version", "--short"], capture_output=True, text=True,
                          check=False)
    if comp.returncode != 0:
        return "the Docker Compose v2 plugin is missing (`docker compose version` failed)"
    return None


def fresh_copy(dest: Path) -> None:
    listing = ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"]  # tracked + new
    files = subprocess.run(listing, cwd=REPO, capture_output=True, check=True).stdout
    for name in filter(None, files.decode().split("\0")):
        src = REPO / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def compose(workdir: Path, *args: str, env: dict[str, str], log: Path | None = None) -> int:
    argv = ["docker", "compose", "-p", PROJECT, *args]
    if log is None:
        return subprocess.run(argv, cwd=workdir, env=env, check=False).returncode
    with log.open("w") as out:
        proc = subprocess.run(argv, cwd=workdir, env=env, stdout=out, stderr=subprocess.STDOUT, check=False)
    return proc.returncode


def check_run(workdir: Path, n: int, env: dict[str, str], seen: list[str]) -> list[str]:
    """Run one mission; the list of failures (empty: all good)."""
    log = workdir / f"compose-up-{n}.log"
    t0 = time.monotonic()
    code = compose(workdir, "up", "--build", "--exit-code-from", "simulator", env=env, log=log)
    wall = time.monotonic() - t0
    failures = []
    if code != 0:
        failures.append(f"run {n}: docker compose up exited {code} (log {log})")
    summary_path = workdir / "out" / "compose" / "summary.json"
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as exc:
        return [*failures, f"run {n}: no readable summary {summary_path}: {exc}"]
    mid = summary.get("mission_id")
    end = summary.get("end_reason")
    if end not in ENDED:
        failures.append(f"run {n}: the mission did not end (end_reason {end!r})")
    folder = workdir / "recordings" / str(mid)
    for service in SERVICES:
        rrd = folder / f"{service}.rrd"
        if not rrd.is_file() or rrd.stat().st_size == 0:
            failures.append(f"run {n}: {rrd} is missing or empty")
        elif rrd.stat().st_uid != os.getuid() or not os.access(rrd, os.R_OK):
            failures.append(f"run {n}: {rrd} is owned by uid {rrd.stat().st_uid}, not by this user")
    if summary_path.stat().st_uid != os.getuid():
        failures.append(f"run {n}: summary.json is owned by uid {summary_path.stat().st_uid}")
    text = log.read_text(errors="replace")
    if "resumed from step" in text or "resumed on request" in text:
        failures.append(f"run {n}: a service resumed an earlier mission (log {log})")
    if mid in seen:
        failures.append(f"run {n}: mission {mid} again: not a new mission")
    seen.append(str(mid))
    say(f"run {n}: exit {code}, mission {mid}, {end}, monitored {summary.get('monitored_ratio')}, "
        f"{summary.get('steps')} steps, {summary.get('mission_time_s')} s simulated in {wall:.0f} s; "
        f"recordings: {', '.join(sorted(p.name for p in folder.glob('*.rrd')))}")
    return failures


def main() -> int:
    why = docker_missing()
    if why is not None:
        say(f"{why}: cannot run the compose check here")
        return 1
    keep = os.environ.get("COMPOSE_CHECK_KEEP") == "1"
    workdir = Path(tempfile.mkdtemp(prefix="mada-compose-check-"))
    env = dict(os.environ)
    env.setdefault("MADA_MAX_TIME", "40")
    env.pop("MADA_MISSION_ID", None)
    env.pop("MADA_RESUME", None)
    env.pop("COMPOSE_PROFILES", None)
    failures: list[str] = []
    try:
        fresh_copy(workdir)
        say(f"fresh copy of the tracked files in {workdir}; MADA_MAX_TIME={env['MADA_MAX_TIME']}")
        made = subprocess.run(["make", "secrets"], cwd=workdir, capture_output=True, text=True, check=False)
        if made.returncode != 0:
            say(f"make secrets failed: {made.stderr.strip()}")
            return 1
        seen: list[str] = []
        for n in (1, 2):
            failures += check_run(workdir, n, env, seen)
    finally:
        compose(workdir, "down", "--remove-orphans", "--timeout", "10", env=env,
                log=workdir / "compose-down.log")
        if not keep and not failures:
            shutil.rmtree(workdir, ignore_errors=True)
    for f in failures:
        say(f"FAIL {f}")
    if failures:
        say(f"failed; files kept in {workdir}")
        return 1
    say("ok: two missions end to end, four recordings each, the second a new mission")
    return 0


if __name__ == "__main__":
    sys.exit(main())
