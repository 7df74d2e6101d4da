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

import atexit
import contextlib
import json
import math
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TextIO, TypeVar

import zenoh
import zenoh.ext

from common.errors import ConfigError
from common.keys import Keys
from common.messages import Message, MessageCounter, MessageError, decode, encode

M = TypeVar("M", bound=Message)
_MODES = ("peer", "client", "router")
_LOG_FIRST = 10  # log every one of the first rejections on a key ...
_LOG_EVERY = 1000  # ... then one line per this many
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


def _deadline(timeout_s: float | None) -> float:
    return math.inf if timeout_s is None else time.monotonic() + max(0.0, float(timeout_s))


def _remaining(deadline: float) -> float | None:
    return None if deadline == math.inf else max(0.0, deadline - time.monotonic())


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


# --------------------------------------------------------------------------- receivers
class Latest(Generic[M]):
    """The newest message on one key (older ones are overwritten, never queued)."""

    def __init__(self, key: str, msg_type: type[M]) -> None:
        self.key = key
        self.msg_type = msg_type
        self._cond = threading.Condition()
        self._msg: M | None = None
        self._seq = 0  # messages received
        self._taken = 0  # value of _seq when the consumer last took
        self._closed = False
        self._t_last = -math.inf  # time.monotonic() of the newest message

    def _offer(self, msg: M) -> None:
        with self._cond:
            self._msg = msg
            self._seq += 1
            self._t_last = time.monotonic()
            self._cond.notify_all()

    def age_s(self) -> float:
        """Wall-clock seconds since the newest message arrived (inf before the first): watchdogs."""
        with self._cond:
            return time.monotonic() - self._t_last

    def _close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def received(self) -> int:
        """How many valid messages arrived so far."""
        with self._cond:
            return self._seq

    def peek(self) -> M | None:
        """The newest message (taken or not), or None if none arrived yet."""
        with self._cond:
            return self._msg

    def take(self, timeout_s: float | None = 0.0) -> M | None:
        """The newest message not taken yet, waiting up to ``timeout_s`` (None = forever)."""
        deadline = _deadline(timeout_s)
        with self._cond:
            while self._seq == self._taken:
                rem = _remaining(deadline)
                if self._closed or rem == 0.0:
                    return None
                self._cond.wait(rem)
            self._taken = self._seq
            return self._msg

    def wait_for(self, predicate: Callable[[M], bool], timeout_s: float | None) -> M | None:
        """The first newest message (the current one included) satisfying ``predicate``, or None."""
        deadline = _deadline(timeout_s)
        with self._cond:
            checked = -1
            while True:
                if self._msg is not None and self._seq != checked:
                    checked = self._seq
                    if predicate(self._msg):
                        self._taken = self._seq
                        return self._msg
                rem = _remaining(deadline)
                if self._closed or rem == 0.0:
                    return None
                self._cond.wait(rem)


class Queue(Generic[M]):
    """Every message on one key, in order, up to ``maxlen`` waiting (lockstep consumers).

    When full, the delivering zenoh thread waits up to ``full_wait_s`` for the consumer; only
    then the oldest message is dropped (counted in ``dropped`` and logged).
    """

    def __init__(self, key: str, msg_type: type[M], maxlen: int, full_wait_s: float,
                 log: Callable[[str], None]) -> None:
        self.key = key
        self.msg_type = msg_type
        self.maxlen = maxlen
        self._full_wait_s = full_wait_s
        self._log = log
        self._cond = threading.Condition()
        self._items: deque[M] = deque()
        self._dropped = 0
        self._closed = False
        self._listeners: list[Callable[[M], None]] = []

    def add_listener(self, listener: Callable[[M], None]) -> None:
        """Call ``listener(msg)`` on the delivering thread after each message is queued."""
        self._listeners.append(listener)

    def _offer(self, msg: M) -> None:
        deadline = _deadline(self._full_wait_s)
        with self._cond:
            while len(self._items) >= self.maxlen and not self._closed:
                rem = _remaining(deadline)
                if rem == 0.0:
                    break
                self._cond.wait(rem)
            if len(self._items) >= self.maxlen:
                self._items.popleft()
                self._dropped += 1
                self._log(f"queue on {self.key} full ({self.maxlen}); dropped the oldest message "
                          f"({self._dropped} so far)")
            self._items.append(msg)
            self._cond.notify_all()
        for listener in self._listeners:
            listener(msg)

    def _close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    @property
    def dropped(self) -> int:
        with self._cond:
            return self._dropped

    def take(self, timeout_s: float | None = 0.0) -> M | None:
        """The oldest waiting message, waiting up to ``timeout_s`` (None = forever)."""
        deadline = _deadline(timeout_s)
        with self._cond:
            while not self._items:
                rem = _remaining(deadline)
                if self._closed or rem == 0.0:
                    return None
                self._cond.wait(rem)
            msg = self._items.popleft()
            self._cond.notify_all()
            return msg

    def drain(self) -> list[M]:
        """Every waiting message, oldest first, without waiting."""
        with self._cond:
            out = list(self._items)
            self._items.clear()
            self._cond.notify_all()
            return out

    def wait_for(self, predicate: Callable[[M], bool], timeout_s: float | None) -> M | None:
        """Consume messages in order until one satisfies ``predicate``; return it (or None)."""
        deadline = _deadline(timeout_s)
        while True:
            msg = self.take(_remaining(deadline))
            if msg is None:
                return None
            if predicate(msg):
                return msg


class LivelinessWatch:
    """The set of live services of one robot namespace, kept current by liveliness tokens."""

    def __init__(self, keys: Keys, on_change: Callable[[frozenset[str]], None] | None,
                 log: Callable[[str], None]) -> None:
        self._keys = keys
        self._on_change = on_change
        self._log = log
        self._cond = threading.Condition()
        self._alive: set[str] = set()

    def _sample(self, sample: zenoh.Sample) -> None:
        try:
            name = self._keys.service_from_liveliness(str(sample.key_expr))
            if name is None:
                return
            with self._cond:
                if sample.kind == zenoh.SampleKind.PUT:
                    self._alive.add(name)
                else:
                    self._alive.discard(name)
                now = frozenset(self._alive)
                self._cond.notify_all()
            if self._on_change is not None:
                self._on_change(now)
        except Exception as exc:  # never raise into zenoh's thread
            self._log(f"liveliness callback failed: {type(exc).__name__}: {exc}")

    def alive(self) -> frozenset[str]:
        with self._cond:
            return frozenset(self._alive)

    def wait_for(self, predicate: Callable[[frozenset[str]], bool], timeout_s: float | None) -> bool:
        """Wait until ``predicate(alive set)`` holds; False on timeout."""
        deadline = _deadline(timeout_s)
        with self._cond:
            while not predicate(frozenset(self._alive)):
                rem = _remaining(deadline)
                if rem == 0.0:
                    return False
                self._cond.wait(rem)
            return True


class Publisher(Generic[M]):
    """Encodes and puts messages on one key."""

    def __init__(self, zpub: Any, key: str, msg_type: type[M] | None, closing: threading.Event) -> None:
        self._zpub = zpub
        self.key = key
        self.msg_type = msg_type
        self._closing = closing

    def has_subscribers(self) -> bool:
        """Whether a subscriber matching the key is known (always True with history: the cache serves)."""
        status = getattr(self._zpub, "matching_status", None)
        return True if status is None else bool(getattr(status, "matching", status))

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait until a matching subscriber is known (start-up handshake); False on timeout."""
        deadline = _deadline(timeout_s)
        while not self.has_subscribers():
            rem = _remaining(deadline)
            if rem == 0.0 or self._closing.is_set():
                return False
            self._closing.wait(0.005 if rem is None else min(0.005, rem))
        return True

    def put(self, msg: M) -> None:
        if self.msg_type is not None and type(msg) is not self.msg_type:
            raise MessageError(f"publisher on {self.key} takes {self.msg_type.__name__}, "
                               f"got {type(msg).__name__}")
        self._zpub.put(encode(msg))


# --------------------------------------------------------------------------- node
class Node:
    """One service's presence on the network: ``with Node(name, keys, zcfg) as node: ...``."""

    def __init__(self, name: str, keys: Keys, zcfg: ZenohConfig | None = None, *,
                 log_stream: TextIO | None = None, announce: bool = True) -> None:
        self.name = name
        self._announce_on_open = announce
        self.keys = keys
        self.token_key = keys.liveliness(name)  # validates the service name
        self.zcfg = zcfg if zcfg is not None else ZenohConfig()
        self.counter = MessageCounter()
        self._log_stream = log_stream
        self._log_lock = threading.Lock()
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []  # zenoh objects to undeclare, in declaration order
        self._receivers: list[Latest | Queue] = []
        self._fanouts: dict[tuple, list[Callable[[Any], None]]] = {}  # (key, type, history) -> sinks
        self._closing = threading.Event()
        self._lock = threading.Lock()
        self._announced = False

    # -- lifecycle -------------------------------------------------------------
    def __enter__(self) -> "Node":
        self.open()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def open(self) -> None:
        if self._session is not None or self._closing.is_set():
            raise RuntimeError(f"node {self.name} is already open or closed (a Node opens once)")
        self._session = open_session(self.zcfg)
        atexit.register(self.close)  # a session left open at exit hangs the interpreter
        if self._announce_on_open:
            try:
                self.announce()
            except BaseException:
                self.close()
                raise

    def announce(self) -> None:
        """Declare the liveliness token. A service created with ``announce=False`` calls this once
        its subscribers are declared, so "alive" also means "ready to receive"."""
        self._track(self.session.liveliness().declare_token(self.token_key))
        self._announced = True

    def healthy(self) -> bool:
        """Open, announced, and connected to a router (client) or to a router or peer (peer)."""
        session = self._session
        if session is None or not self._announced or self._closing.is_set():
            return False
        try:
            info = session.info
            if list(info.routers_zid()):
                return True
            return self.zcfg.mode != "client" and bool(list(info.peers_zid()))
        except Exception:  # the session is closing
            return False

    def close(self) -> None:
        """Undeclare every subscriber, queryable, publisher and the token; close the session."""
        with self._lock:
            session, self._session = self._session, None
            entities, self._entities = self._entities, []
        if session is None:
            return
        self._closing.set()
        for r in self._receivers:
            r._close()
        for ent in reversed(entities):
            with contextlib.suppress(Exception):
                ent.undeclare()
        with contextlib.suppress(Exception):
            session.close()
        atexit.unregister(self.close)

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError(f"node {self.name} is not open")
        return self._session

    @property
    def closing(self) -> threading.Event:
        """Set once ``close`` started."""
        return self._closing

    # -- logging ---------------------------------------------------------------
    def log(self, text: str) -> None:
        """One line on stderr, prefixed with the service name."""
        stream = self._log_stream if self._log_stream is not None else sys.stderr
        with self._log_lock:
            print(f"[{self.name}] {text}", file=stream, flush=True)

    def reject(self, key: str, error: str) -> None:
        """Count and log a refused message (a malformed payload, or one that breaks a mission rule)."""
        self._reject(key, error)

    def _reject(self, key: str, error: str) -> None:
        n = self.counter.reject(key, error)
        if n <= _LOG_FIRST or n % _LOG_EVERY == 0:
            self.log(f"rejected payload #{n} on {key}: {error}")

    def _track(self, entity: Any) -> Any:
        with self._lock:
            if self._session is None:
                with contextlib.suppress(Exception):
                    entity.undeclare()
                raise RuntimeError(f"node {self.name} is closed")
            self._entities.append(entity)
        return entity

    # -- publish / subscribe ---------------------------------------------------
    def publisher(self, key: str, *, msg_type: type[M] | None = None, history: int = 0,
                  block: bool = False) -> Publisher[M]:
        """A publisher on ``key``.

        ``history > 0`` keeps that many samples for late joiners (``latest(..., history=True)``);
        ``block`` makes a congested link wait instead of dropping (lockstep keys: clock, cmd_vel).
        """
        if not (isinstance(history, int) and history >= 0):
            raise ConfigError(f"publisher history must be an integer >= 0, got {history!r}")
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        if history:
            zpub = zenoh.ext.declare_advanced_publisher(
                self.session, key, congestion_control=cc, cache=zenoh.ext.CacheConfig(history),
                publisher_detection=True,
            )
        else:
            zpub = self.session.declare_publisher(key, congestion_control=cc)
        return Publisher(self._track(zpub), key, msg_type, self._closing)

    def _subscribe(self, key: str, msg_type: type[M], sink: Callable[[M], None], history: bool) -> None:
        """Add ``sink`` to the one zenoh subscriber of (key, type, history): one decode per sample."""
        ident = (key, msg_type, history)
        with self._lock:
            fan = self._fanouts.get(ident)
            if fan is not None:
                fan.append(sink)
                return
            fan = self._fanouts[ident] = [sink]

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                if sample.kind != zenoh.SampleKind.PUT:
                    return
                msg = decode(sample.payload.to_bytes(), msg_type)
            except MessageError as exc:
                self._reject(key, str(exc))
                return
            except Exception as exc:  # never raise into zenoh's thread
                self._reject(key, f"unexpected {type(exc).__name__}: {exc}")
                return
            self.counter.accept(key)
            for deliver in tuple(fan):
                try:
                    deliver(msg)
                except Exception as exc:
                    self.log(f"delivery on {key} failed: {type(exc).__name__}: {exc}")

        if history:
            sub = zenoh.ext.declare_advanced_subscriber(
                self.session, key, on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
            )
        else:
            sub = self.session.declare_subscriber(key, on_sample)
        self._track(sub)

    def _checked(self, key: str, sink: Callable[[M], None], check: Callable[[M], None] | None):
        """``sink`` behind ``check(msg)``: a ``MessageError`` from it refuses the message (counted)."""
        if check is None:
            return sink

        def deliver(msg: M) -> None:
            try:
                check(msg)
            except MessageError as exc:
                self._reject(key, str(exc))
                return
            sink(msg)

        return deliver

    def latest(self, key: str, msg_type: type[M], *, history: bool = False,
               check: Callable[[M], None] | None = None) -> Latest[M]:
        """Subscribe keeping only the newest message; ``history`` fetches a late joiner's cache.

        ``check(msg)`` (common.message_rules) may refuse a decoded message by raising MessageError."""
        rx: Latest[M] = Latest(key, msg_type)
        self._receivers.append(rx)
        self._subscribe(key, msg_type, self._checked(key, rx._offer, check), history)
        return rx

    def queue(self, key: str, msg_type: type[M], maxlen: int, *, full_wait_s: float = 1.0,
              history: bool = False, check: Callable[[M], None] | None = None) -> Queue[M]:
        """Subscribe keeping every message in order (at most ``maxlen`` waiting); ``check`` as in latest."""
        if not (isinstance(maxlen, int) and maxlen >= 1):
            raise ConfigError(f"queue maxlen must be a positive integer, got {maxlen!r}")
        if not (math.isfinite(full_wait_s) and full_wait_s >= 0):
            raise ConfigError(f"queue full_wait_s must be a non-negative number, got {full_wait_s!r}")
        rx: Queue[M] = Queue(key, msg_type, maxlen, full_wait_s, self.log)
        self._receivers.append(rx)
        self._subscribe(key, msg_type, self._checked(key, rx._offer, check), history)
        return rx

    # -- query / reply ---------------------------------------------------------
    def queryable(self, key: str, handler: Callable[[], Message | None]) -> None:
        """Answer ``get(key)`` with ``handler()`` (None answers "not available")."""

        def on_query(query: zenoh.Query) -> None:
            with query:  # drops the query (finalises it for the querier) at the end
                try:
                    msg = handler()
                    if msg is None:
                        query.reply_err(f"{key}: not available yet".encode())
                    else:
                        query.reply(key, encode(msg))
                except Exception as exc:  # never raise into zenoh's thread
                    self.log(f"queryable {key} failed: {type(exc).__name__}: {exc}")
                    with contextlib.suppress(Exception):
                        query.reply_err(f"{key}: {type(exc).__name__}: {exc}".encode())

        self._track(self.session.declare_queryable(key, on_query))

    def get(self, key: str, msg_type: type[M], timeout_s: float = 2.0) -> M | None:
        """Query ``key`` until a valid ``msg_type`` reply arrives or ``timeout_s`` passes."""
        deadline = _deadline(timeout_s)
        while not self._closing.is_set():
            rem = _remaining(deadline)
            if rem == 0.0:
                return None
            # a service never asks itself: only other sessions' queryables answer
            replies = self.session.get(key, timeout=max(rem, 1e-3), allowed_destination=zenoh.Locality.REMOTE)
            for reply in replies:
                sample = reply.ok
                if sample is None:
                    continue  # "not available yet" or a failing queryable: ask again
                try:
                    msg = decode(sample.payload.to_bytes(), msg_type)
                except MessageError as exc:
                    self._reject(key, str(exc))
                    continue
                self.counter.accept(key)
                return msg
            # no (valid) reply yet: the queryable may not be declared or known yet
            rem = _remaining(deadline)
            self._closing.wait(0.02 if rem is None else min(0.02, rem))
        return None

    # -- liveliness ------------------------------------------------------------
    def watch_liveliness(self, on_change: Callable[[frozenset[str]], None] | None = None) -> LivelinessWatch:
        """Track the live services of this robot (this node included); ``on_change(set)`` on changes."""
        watch = LivelinessWatch(self.keys, on_change, self.log)
        self._track(self.session.liveliness().declare_subscriber(
            self.keys.liveliness_all, watch._sample, history=True
        ))
        return watch
