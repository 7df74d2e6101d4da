"""Joining the inputs of one control step from several keys (lockstep mode).

Every message carries the simulator's step k. A service in lockstep processes step k once it
holds the step-k message of each of its inputs, in order, never skipping a step it has all the
inputs of. A step it has already processed that arrives again (the simulator resends a step
whose answer did not come back in time) is reported as a duplicate so the service can resend
its cached answer: the exchange is idempotent.

The simulator publishes step k + 1 only once step k is answered, so after step k a service only
ever legitimately receives k + 1 or a repeat: any other step (``common.message_rules.StepWindow``:
ahead of k + 1, far behind, or beyond the mission's last step) is refused, counted and logged
through ``on_reject``, and the first message of a step wins over later ones of the same step.
One stray message therefore never moves the joiner (issue 18: one scan with step 2**62 used to
mark that step done, and every real step after it counted as a repeat).
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from common.message_rules import StepWindow
from services.runtime import Latest, Queue

_NO_LIMIT = 2**63 - 1


@dataclass(frozen=True)
class Joined:
    step: int
    msgs: dict[str, Any]
    duplicate: bool  # this step was processed before: resend the cached answer
    early: bool = False  # only the ``early`` inputs of a step not yet complete (they stay queued)


class StepJoiner:
    """The inputs of each step, joined from several queues; the consumer wakes once per step.

    The delivering threads note which steps arrived and wake the consumer only when a step
    has all its inputs: a stage is not interrupted by every message of a burst (each early wake
    would take the interpreter lock from the thread decoding the next message).
    """

    def __init__(
        self,
        queues: dict[str, Queue],
        *,
        keep_steps: int = 64,
        required: tuple[str, ...] | None = None,
        early: tuple[str, ...] = (),
        max_step: int | None = None,
        on_reject: Callable[[str, str], None] | None = None,
    ) -> None:
        """``required``: the inputs that make a step complete (default: all); the others are joined
        when present. ``early``: inputs that, once all in for a step not yet complete, are handed out
        once ahead (``Joined.early``), so the stage can prepare while the rest of the step arrives.
        ``max_step``: the mission's last step; ``on_reject(key, reason)`` gets every refused message."""
        self._queues = queues
        self._required = tuple(queues) if required is None else tuple(required)
        self._early = tuple(early)
        if not self._required or not set(self._required) | set(self._early) <= set(queues):
            raise ValueError("required and early name queues of the joiner (required not empty)")
        self._buf: dict[str, dict[int, Any]] = {name: {} for name in queues}
        self._window = StepWindow(_NO_LIMIT if max_step is None else int(max_step), keep=keep_steps)
        self._on_reject = on_reject
        self._last_early = -1  # newest step handed out early
        self._keep = keep_steps
        self._cond = threading.Condition()
        self._arrived: dict[str, set[int]] = {name: set() for name in queues}  # a superset of the steps held
        for name, q in queues.items():
            q.add_listener(functools.partial(self._offered, name))

    @property
    def last_step(self) -> int:
        return self._window.last

    @property
    def _last_done(self) -> int:
        return self._window.last

    def retract(self, step: int) -> None:
        """The service refused step ``step`` just handed out (a message broke a mission rule before it
        changed any state): take it again when it is resent, as if it had never arrived."""
        with self._cond:
            if self._window.last == int(step):
                self._window.last = int(step) - 1

    def resume_after(self, step: int) -> None:
        """Continue after ``step`` (a service restored from its stored state)."""
        with self._cond:
            self._window.last = int(step)

    def _offered(self, name: str, msg: Any) -> None:  # a delivering thread, after the queue took msg
        step = int(msg.step)
        with self._cond:
            self._arrived[name].add(step)
            if self._complete(step, self._required) or (
                step > self._last_early and self._complete(step, self._early)
            ):
                self._cond.notify_all()

    def _complete(self, step: int, names: tuple[str, ...]) -> bool:
        return bool(names) and all(step in self._arrived[n] for n in names)

    def _drain(self) -> None:
        for name, q in self._queues.items():
            buf = self._buf[name]
            for msg in q.drain():
                step = int(msg.step)
                why = self._window.why_not(step)
                if why is not None:
                    if self._on_reject is not None:
                        self._on_reject(q.key, why)
                    continue
                buf.setdefault(step, msg)  # the first message of a step wins

    def next(self, timeout_s: float, *, stop=None) -> Joined | None:
        """The next complete step, or None after ``timeout_s`` (or once ``stop`` is set)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                # drained under the lock: a message queued after its queue was drained is noted by
                # its listener once we wait, so no complete step goes unnoticed
                self._drain()
                self._arrived = {name: set(b) for name, b in self._buf.items()}
                common = set.intersection(*(self._arrived[n] for n in self._required))
                if common:
                    break
                if self._early:
                    ready = [s for s in set.intersection(*(self._arrived[n] for n in self._early))
                             if s > self._last_done and s > self._last_early]
                    if ready:
                        k = min(ready)
                        self._last_early = k
                        return Joined(k, {n: self._buf[n][k] for n in self._early}, False, early=True)
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (stop is not None and stop.is_set()):
                    return None
                self._cond.wait(min(remaining, 0.05))  # a condition wait (0.05 s: to notice ``stop``)
        k = min(common)
        msgs = {name: b.pop(k) for name, b in self._buf.items() if k in b}
        duplicate = k <= self._last_done
        if not duplicate:
            self._window.last = k
            for name, b in self._buf.items():  # inputs of older steps can never complete now
                for old in [s for s in b if s < k - self._keep]:
                    del b[old]
                for ahead in [s for s in b if s > k + 1]:  # held before the first step: out of the window
                    del b[ahead]
                    if self._on_reject is not None:
                        self._on_reject(self._queues[name].key, self._window.why_not(ahead) or "")
        return Joined(k, msgs, duplicate)


class NewestInputs:
    """Real-time mode: on each new message of ``trigger``, the newest message of every input.

    Older messages are overwritten, never queued, so a slow stage never builds a backlog.
    """

    def retract(self, step: int) -> None:
        """Nothing to undo in real time: the next newest message comes anyway."""

    def __init__(self, latest: dict[str, Latest], *, trigger: str) -> None:
        self._latest = latest
        self._trigger = trigger

    def next(self, timeout_s: float, *, stop=None) -> Joined | None:
        msg = self._latest[self._trigger].take(timeout_s=timeout_s)
        if msg is None:
            return None
        msgs = {name: rx.peek() for name, rx in self._latest.items() if name != self._trigger}
        if any(v is None for v in msgs.values()):
            return None  # an input has not arrived yet
        msgs[self._trigger] = msg
        return Joined(int(msg.step), msgs, duplicate=False)
