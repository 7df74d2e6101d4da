"""`python -m services.runtime.health SERVICE`: exit 0 if SERVICE is alive.

Two ways, both used as docker compose healthchecks:

- ``--heartbeat FILE`` (the compose file's): FILE, which the service rewrites every 2 s while it
  is announced and connected to the router (``MADA_HEARTBEAT``), names SERVICE and is at most
  ``--max-age`` seconds old. Reads one small file: no zenoh session, ~20 ms of CPU, so cheap
  enough to probe every few seconds on a 2-core robot computer.
- otherwise: SERVICE's liveliness token is on the network (opens a zenoh session, ~0.8 s of CPU
  and 85 MB: for a check by hand). Options as the services' (``--robot``, ``--connect``, ... or
  the MADA_* environment variables).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path


def heartbeat_ok(path: Path, service: str, max_age_s: float, *,
                 now_s: float | None = None) -> tuple[bool, str]:
    """(alive, why) from a heartbeat file "<service> <unix time>"."""
    try:
        words = path.read_text(encoding="utf-8").split()
    except OSError as exc:
        return False, f"no heartbeat file {path} ({exc.strerror})"
    try:
        name, stamp = words[0], float(words[1])
    except (IndexError, ValueError):
        return False, f"heartbeat file {path} is not '<service> <unix time>'"
    if name != service:
        return False, f"heartbeat file {path} is {name}'s, not {service}'s"
    age = (time.time() if now_s is None else now_s) - stamp
    if age > max_age_s:
        return False, f"last heartbeat {age:.1f} s ago (more than {max_age_s:g} s)"
    return True, f"heartbeat {age:.1f} s ago"


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    args_in = list(sys.argv[1:] if argv is None else argv)
    if "--heartbeat" in args_in:  # the cheap path: no zenoh import
        p = argparse.ArgumentParser(prog="mada-health")
        p.add_argument("service")
        p.add_argument("--heartbeat", type=Path, required=True, help="the service's MADA_HEARTBEAT file")
        p.add_argument("--max-age", type=float, default=10.0, help="seconds the heartbeat may be old")
        args = p.parse_args(args_in)
        ok, why = heartbeat_ok(args.heartbeat, args.service, args.max_age)
        print(f"{args.service}: {'alive' if ok else 'not alive'} ({why})")
        return 0 if ok else 1

    from common.errors import UserInputError
    from common.keys import Keys
    from services.runtime import Node
    from services.runtime.service_base import ServiceParser, add_service_options, zenoh_config_from_args

    parser = ServiceParser(prog="mada-health", description=__doc__.splitlines()[0])
    add_service_options(parser)
    parser.add_argument("service", help="service name: simulator, bridge, perception, planner or follower")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the token")
    args = parser.parse_args(args_in)
    try:
        with Node("health-check", Keys(args.robot), zenoh_config_from_args(args)) as node:
            watch = node.watch_liveliness()
            ok = watch.wait_for(lambda alive: args.service in alive, timeout_s=args.timeout)
    except UserInputError as exc:
        sys.stderr.write(f"mada-health: error: {exc}\n")
        return 2
    print(f"{args.service}: {'alive' if ok else 'not alive'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
