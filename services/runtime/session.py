"""Zenoh sessions of the MADA services: explicit endpoints, signal handling, a steady pace.

- ``ZenohConfig`` / ``open_session``: explicit ``tcp/...`` endpoints, multicast scouting off;
- ``install_signal_handlers`` turns SIGTERM/SIGINT into a stop event; ``Pacer`` keeps a period.
"""

import json
import math
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from common.errors import ConfigError

_MODES = ("peer", "client", "router")
LOOPBACK_LISTEN = "tcp/127.0.0.1:0"  # where a peer or router listens when no endpoint is given


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now (for loopback tests)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int) -> str:
    """The zenoh endpoint ``tcp/127.0.0.1:<port>``."""
    return f"tcp/127.0.0.1:{int(port)}"


@dataclass(frozen=True)
class ZenohConfig:
    """How a service joins the Zenoh network."""

    mode: str = "peer"  # "peer" | "client" | "router"
    listen: tuple[str, ...] = ()  # endpoints to listen on, e.g. "tcp/127.0.0.1:7447"; none: loopback only
    connect: tuple[str, ...] = ()  # endpoints to connect to
    multicast_scouting: bool = False  # UDP multicast discovery (off: explicit endpoints only)
    config_file: str | None = None  # optional JSON5 zenoh config; the fields above override it

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ConfigError(f"zenoh mode must be one of {', '.join(_MODES)}, got {self.mode!r}")
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if isinstance(value, str) or not isinstance(value, tuple | list):
                raise ConfigError(f"zenoh {name} must be a list of endpoints, got {value!r}")
            for ep in value:
                if not isinstance(ep, str) or "/" not in ep or ep.startswith("/"):
                    raise ConfigError(f"zenoh {name} endpoint must look like 'tcp/HOST:PORT', got {ep!r}")
            object.__setattr__(self, name, tuple(value))
        if not isinstance(self.multicast_scouting, bool):
            raise ConfigError("zenoh multicast_scouting must be true or false")
        if self.config_file is not None:
            if not Path(self.config_file).is_file():
                raise ConfigError(f"zenoh config file {self.config_file!r} does not exist")
            object.__setattr__(self, "config_file", str(self.config_file))
        if self.mode == "client" and not self.connect:
            raise ConfigError("zenoh client mode needs at least one connect endpoint")


def zenoh_config(cfg: ZenohConfig) -> zenoh.Config:
    """The ``zenoh.Config`` of a ``ZenohConfig`` (file first, then the explicit fields)."""
    try:
        conf = zenoh.Config.from_file(cfg.config_file) if cfg.config_file else zenoh.Config()
        conf.insert_json5("mode", json.dumps(cfg.mode))
        if cfg.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
        elif cfg.mode != "client" and not cfg.config_file:
            # zenoh's own default, tcp/[::]:0, is every interface: a service started without --listen
            # would be reachable from other hosts (issue 18). Loopback unless told otherwise.
            conf.insert_json5("listen/endpoints", json.dumps([LOOPBACK_LISTEN]))
        if cfg.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
        conf.insert_json5("timestamping/enabled", "true")  # needed by publishers with history
    except zenoh.ZError as exc:
        raise ConfigError(f"invalid zenoh configuration: {exc}") from None
    return conf


def open_session(cfg: ZenohConfig) -> zenoh.Session:
    """Open a zenoh session; the caller must close it (use ``with open_session(cfg) as s:``)."""
    conf = zenoh_config(cfg)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ConfigError(f"cannot open the zenoh session (listen {list(cfg.listen)}, "
                          f"connect {list(cfg.connect)}): {exc}") from None


def install_signal_handlers(stop_event: threading.Event) -> Callable[[], None]:
    """SIGTERM / SIGINT set ``stop_event`` (a second SIGINT raises KeyboardInterrupt).

    Main thread only. Returns a function restoring the previous handlers.
    """
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}

    def handler(signum: int, _frame: Any) -> None:
        if signum == signal.SIGINT and stop_event.is_set():
            raise KeyboardInterrupt
        stop_event.set()

    for sig in previous:
        signal.signal(sig, handler)

    def restore() -> None:
        for sig, old in previous.items():
            signal.signal(sig, old)

    return restore


class Pacer:
    """A fixed-rate loop that never catches up: after a stall (SIGSTOP, a slow step, a loaded
    machine) the next tick is one period from now, not the missed ticks run back to back.

    ``wait()`` sleeps until the next tick (on ``stop``, so a stop ends the wait) and returns how many
    ticks were skipped (0 normally). A real-time simulator must not run missed steps blind: after a
    10 s stall it ran 73 steps in 2 s with the control lagging behind, and hit a wall (issue 18).
    """

    def __init__(self, period_s: float, stop: threading.Event) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ConfigError(f"a loop period must be a positive number, got {period_s!r}")
        self.period_s = float(period_s)
        self._stop = stop
        self._next = time.monotonic() + self.period_s
        self.skipped = 0  # ticks skipped so far

    def wait(self) -> int:
        self._stop.wait(max(0.0, self._next - time.monotonic()))  # the rate, not a synchronisation
        now = time.monotonic()
        late = int((now - self._next) // self.period_s)
        if late >= 1:  # behind by a whole period or more: start again from now
            self._next = now + self.period_s
            self.skipped += late
            return late
        self._next += self.period_s
        return 0

