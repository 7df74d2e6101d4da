"""The runtime every MADA process shares: the Zenoh glue, the service skeleton, lockstep, state.

The paper runs MADA as ROS nodes (Marchukov & Montano, Sec. 8); here each stage of Fig. 3 /
Sec. 7 (perception Sec. 7.2.1 / Alg. 3, high-level planner Sec. 7.2.2 / Alg. 2, FMM path
Sec. 7.1, follower Sec. 7.2.3 / Alg. 4-5) is a process, and this package is what they share:

- ``session``: ``ZenohConfig`` / ``open_session``: explicit ``tcp/...`` endpoints, multicast
  scouting off;
- ``node``: ``Node``, one ``with`` block per process; it opens the session, declares the liveliness
  token ``keys.liveliness(name)``, and undeclares everything and closes the session on exit (also
  on KeyboardInterrupt; ``install_signal_handlers`` turns SIGTERM/SIGINT into a stop event);
- ``receivers``: ``node.latest``, newest sample only (a slow stage never builds a backlog);
  ``node.queue``, a bounded FIFO for lockstep consumers that must not drop; callbacks only decode
  and hand over; bad payloads are refused by ``common.messages.decode``, counted in
  ``node.counter`` and logged as one line on stderr, never raised into zenoh's threads;
- ``service_base`` (options, the mission set-up over the network, Rerun), ``service_config`` (the
  typed ``ServiceConfig``), ``step_service`` (the one skeleton of perception, planner, follower),
  ``mission_host`` (what the simulator and the bridge serve);
- ``lockstep`` (joining a step's inputs), ``checkpoint`` (write-ahead log and snapshots);
- ``mission_options`` (the mission options of the simulator, the bridge and the commands),
  ``output_files`` (whole-or-absent outputs);
- ``health`` (the healthcheck), ``container`` (the image's entrypoint).

The names of ``session``, ``node`` and ``receivers`` are importable from the package itself
(``from services.runtime import Node``); they are loaded on first use, so a module of this package
that needs no zenoh (``health --heartbeat``, ``container``, ``mission_options`` for ``mada
--version``) does not import it. No module-level state: everything lives in the ``Node``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from services.runtime.node import Node
    from services.runtime.receivers import Latest, LivelinessWatch, Publisher, Queue
    from services.runtime.session import (
        LOOPBACK_LISTEN,
        Pacer,
        ZenohConfig,
        free_tcp_port,
        install_signal_handlers,
        loopback_endpoint,
        open_session,
        zenoh_config,
    )

_MODULE_OF = {
    "Node": "node",
    "Latest": "receivers", "LivelinessWatch": "receivers", "Publisher": "receivers", "Queue": "receivers",
    "LOOPBACK_LISTEN": "session", "Pacer": "session", "ZenohConfig": "session", "free_tcp_port": "session",
    "install_signal_handlers": "session", "loopback_endpoint": "session", "open_session": "session",
    "zenoh_config": "session",
}

__all__ = [
    "LOOPBACK_LISTEN", "Latest", "LivelinessWatch", "Node", "Pacer", "Publisher", "Queue", "ZenohConfig",
    "free_tcp_port", "install_signal_handlers", "loopback_endpoint", "open_session", "zenoh_config",
]


def __getattr__(name: str) -> object:
    """``services.runtime.Node`` and the other names above, from their module on first use (PEP 562)."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
