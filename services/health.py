"""`python -m services.health SERVICE`: exit 0 if SERVICE's liveliness token is on the network.

Used as the docker compose healthcheck of every service. Options as the services' (`--robot`,
`--connect`, ... or the MADA_* environment variables).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from common.errors import UserInputError
from common.keys import Keys
from services.runtime import Node
from services.service_base import ServiceParser, add_service_options, zenoh_config_from_args


def main(argv: Sequence[str] | None = None) -> int:
    parser = ServiceParser(prog="mada-health", description=__doc__.splitlines()[0])
    add_service_options(parser)
    parser.add_argument("service", help="service name: simulator, perception, planner or follower")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the token")
    args = parser.parse_args(argv)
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
