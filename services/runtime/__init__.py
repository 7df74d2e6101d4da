"""The shared Zenoh runtime of every MADA service: session, typed pub/sub, queries, liveliness.

The paper runs MADA as ROS nodes (Marchukov & Montano, Sec. 8); here each stage of Fig. 3 /
Sec. 7 (perception Sec. 7.2.1 / Alg. 3, high-level planner Sec. 7.2.2 / Alg. 2, FMM path
Sec. 7.1, follower Sec. 7.2.3 / Alg. 4-5) is a process, and this module is the glue they share:

- ``ZenohConfig`` / ``open_session``: explicit ``tcp/...`` endpoints, multicast scouting off;
- ``Node``: one ``with`` block per process; it opens the session, declares the liveliness token
  ``keys.liveliness(name)``, and undeclares everything and closes the session on exit (also on
  KeyboardInterrupt; ``install_signal_handlers`` turns SIGTERM/SIGINT into a stop event);
- ``node.latest``: newest sample only (a slow stage never builds a backlog); ``node.queue``: a
  bounded FIFO for lockstep consumers that must not drop; callbacks only decode and hand over;
- bad payloads are refused by ``common.messages.decode``, counted in ``node.counter`` and logged
  as one line on stderr, never raised into zenoh's threads.

No module-level state: everything lives in the ``Node``.
"""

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

__all__ = [
    "LOOPBACK_LISTEN", "Latest", "LivelinessWatch", "Node", "Pacer", "Publisher", "Queue", "ZenohConfig",
    "free_tcp_port", "install_signal_handlers", "loopback_endpoint", "open_session", "zenoh_config",
]
