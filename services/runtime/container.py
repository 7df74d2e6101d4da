"""`python -m services.runtime.container CMD ...`: the entrypoint of the mada image (docker compose).

The container starts as root only to do two things, then runs CMD as the host user:

1. **Whose files.** The service runs as the uid:gid that owns its secret
   (``MADA_RUN_AS_OWNER_OF``, by default ``/run/secrets/zenoh_client.json5``). Compose bind-mounts
   a file secret with the host file's owner and mode, so that owner is the host user who ran
   ``make secrets``: the 0600 secret stays 0600 on the host and is still readable in the
   container, and every recording, snapshot and summary the service writes belongs to the host
   user (readable and removable by them afterwards), whatever their uid (root, 1000 or any
   other). Without the file (``docker run`` by hand) it runs as the image's ``mada`` user.
2. **Writable folders.** Each folder of ``MADA_WRITABLE`` (colon-separated) is created if needed
   and, when it belongs to someone else (Docker creates a missing bind-mounted folder as root),
   given to that uid:gid: only the folder itself, never what is inside.

Then it drops every group and privilege (setgroups, setgid, setuid) and execs CMD. Already
non-root (``user:`` in compose, rootless Docker): it execs CMD directly.
"""

from __future__ import annotations

import os
import pwd
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

DEFAULT_OWNER_OF = "/run/secrets/zenoh_client.json5"
FALLBACK_USER = "mada"  # the image's user (Dockerfile), when there is no secret to take the owner of


@dataclass(frozen=True)
class RunAs:
    uid: int
    gid: int
    why: str  # one line for the log


def run_as(env: Mapping[str, str]) -> RunAs:
    """The uid:gid to run as: the owner of the secret, else the image's user, else nobody."""
    owner_of = env.get("MADA_RUN_AS_OWNER_OF", DEFAULT_OWNER_OF)
    try:
        st = os.stat(owner_of)
        return RunAs(st.st_uid, st.st_gid, f"uid {st.st_uid}:{st.st_gid}, the owner of {owner_of}")
    except OSError:
        pass
    try:
        pw = pwd.getpwnam(FALLBACK_USER)
        return RunAs(pw.pw_uid, pw.pw_gid, f"user {FALLBACK_USER} ({owner_of} is missing)")
    except KeyError:
        return RunAs(65534, 65534, f"nobody ({owner_of} and user {FALLBACK_USER} are missing)")


def writable_dirs(env: Mapping[str, str]) -> list[Path]:
    return [Path(p) for p in env.get("MADA_WRITABLE", "").split(":") if p.strip()]


def prepare_dirs(dirs: Sequence[Path], who: RunAs) -> list[str]:
    """Create each folder and give it to ``who`` when someone else owns it; what was done."""
    done = []
    for d in dirs:
        d.mkdir(parents=True, exist_ok=True)
        st = d.stat()
        if st.st_uid != who.uid:
            os.chown(d, who.uid, who.gid)
            done.append(f"{d} (was {st.st_uid}:{st.st_gid})")
    return done


def child_env(env: Mapping[str, str], who: RunAs) -> dict[str, str]:
    """The environment of CMD: HOME of the user, or /tmp for a uid without a passwd entry."""
    out = dict(env)
    try:
        out["HOME"] = pwd.getpwuid(who.uid).pw_dir
    except KeyError:
        out["HOME"] = "/tmp"
    if not os.access(out["HOME"], os.W_OK) and who.uid != 0:
        out["HOME"] = "/tmp"
    return out


def main(argv: Sequence[str] | None = None) -> int:
    cmd = list(sys.argv[1:] if argv is None else argv)
    if not cmd:
        sys.stderr.write("mada-container: usage: python -m services.runtime.container CMD [ARGS...]\n")
        return 2
    env = dict(os.environ)
    if os.geteuid() == 0:
        who = run_as(env)
        try:
            changed = prepare_dirs(writable_dirs(env), who)
        except OSError as exc:
            sys.stderr.write(f"mada-container: error: cannot prepare {exc.filename}: {exc.strerror}\n")
            return 2
        note = f"; folders given to it: {', '.join(changed)}" if changed else ""
        sys.stderr.write(f"mada-container: running {cmd[0]} as {who.why}{note}\n")
        env = child_env(env, who)
        os.setgroups([])
        os.setgid(who.gid)
        os.setuid(who.uid)
    try:
        os.execvpe(cmd[0], cmd, env)
    except OSError as exc:
        sys.stderr.write(f"mada-container: error: cannot run {cmd[0]}: {exc.strerror}\n")
        return 127
    return 0  # not reached


if __name__ == "__main__":
    raise SystemExit(main())
