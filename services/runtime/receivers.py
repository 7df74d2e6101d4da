"""What a service receives and sends on one key: the newest sample (`Latest`), a bounded FIFO (`Queue`),
the liveliness of the other processes (`LivelinessWatch`) and a typed publisher (`Publisher`).

Callbacks only decode and hand over; every wait has a deadline.
"""

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from common.keys import Keys
from common.messages import Message, MessageError, encode

M = TypeVar("M", bound=Message)


def _deadline(timeout_s: float | None) -> float:
    return math.inf if timeout_s is None else time.monotonic() + max(0.0, float(timeout_s))


def _remaining(deadline: float) -> float | None:
    return None if deadline == math.inf else max(0.0, deadline - time.monotonic())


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


