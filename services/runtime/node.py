"""The ``Node``: one ``with`` block per process (session, liveliness token, typed pub/sub, queries).

It opens the session, declares the liveliness token ``keys.liveliness(name)``, and undeclares
everything and closes the session on exit (also on KeyboardInterrupt). Bad payloads are refused by
``common.messages.decode``, counted in ``node.counter`` and logged as one line on stderr, never raised
into zenoh's threads.
"""

import atexit
import contextlib
import math
import sys
import threading
from collections.abc import Callable
from typing import Any, TextIO, TypeVar

import zenoh
import zenoh.ext

from common.errors import ConfigError
from common.keys import Keys
from common.messages import Message, MessageCounter, MessageError, decode, encode
from services.runtime.receivers import Latest, LivelinessWatch, Publisher, Queue, _deadline, _remaining
from services.runtime.session import ZenohConfig, open_session

M = TypeVar("M", bound=Message)
_LOG_FIRST = 10  # log every one of the first rejections on a key ...
_LOG_EVERY = 1000  # ... then one line per this many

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
        msg_type = self._bound(key, msg_type)
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        if history:
            zpub = zenoh.ext.declare_advanced_publisher(
                self.session, key, congestion_control=cc, cache=zenoh.ext.CacheConfig(history),
                publisher_detection=True,
            )
        else:
            zpub = self.session.declare_publisher(key, congestion_control=cc)
        return Publisher(self._track(zpub), key, msg_type, self._closing)

    def _bound(self, key: str, msg_type: type[M] | None) -> type[M] | None:
        """``msg_type``, checked against the type `common.keys.KEY_TYPES` binds to ``key`` (the bound
        type when None); a mismatch is a ConfigError."""
        bound = self.keys.type_of(key)
        if msg_type is None:
            return bound
        if bound is not None and msg_type is not bound:
            raise ConfigError(
                f"{key} carries {bound.__name__}, not {msg_type.__name__} (common.keys.KEY_TYPES)"
            )
        return msg_type

    def _subscribe(self, key: str, msg_type: type[M], sink: Callable[[M], None], history: bool) -> None:
        """Add ``sink`` to the one zenoh subscriber of (key, type, history): one decode per sample."""
        self._bound(key, msg_type)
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
        self._bound(key, msg_type)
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
