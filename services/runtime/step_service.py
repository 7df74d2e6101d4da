"""The one skeleton of a step service (perception, planner, follower): `run_steps` and its hooks.

A step service answers the simulator's (or the bridge's) steps. `run_steps` owns what they all do:

1. open the state store (``--state-dir``) and resume from it (services/runtime/checkpoint.py);
2. let the service declare its queryables, publishers and inputs (`StepService.declare`): a
   `StepJoiner` in lockstep (which continues after the resumed step), `NewestInputs` in real time;
3. watch ``sim_status`` (the end of the mission), announce, open the recording;
4. loop until the mission ends or the process is stopped: take the next step; refuse it if its
   stamp goes back (`stamp_key`); on a first step ask a peer for the cells seen so far
   (`asks_peers`); write the step's inputs to the log *before* they enter the state; run the
   step (an exception refuses the step, the service goes on); publish; record; ``step_done``
   (which may snapshot). A repeated step is answered from the state's cache, unrecorded;
5. flush the recording, close the store, `StepService.finish`.

A service supplies only its inputs (`declare`), its step (`step`, on its state object, whose
``replay`` the store uses), what it publishes (`publish`) and what it records (`open_log`, `log`);
the hooks `early` (the follower's preview), `gather` (the planner's real-time merge of observed
deltas) and `finish` (the planner's figure) are where one of them differs. The simulator drives the
clock and the bridge talks to a robot: they are no step services (services/runtime/mission_host.py).
"""

from __future__ import annotations

import threading
import time
from typing import Any

from common import messages as m
from common.mission.setup import MissionSetup
from services.runtime import Node
from services.runtime.checkpoint import open_store, pack_messages, resume, resume_joiner
from services.runtime.lockstep import Joined, NewestInputs, StepJoiner
from services.runtime.service_base import (
    NetworkSetup,
    fetch_snapshot,
    open_service_recording,
    refuse_step,
    stamp_guard,
)
from services.runtime.service_config import ServiceConfig

WAIT_S = 0.25  # how long one wait for a step lasts before the loop looks at stop and the end again


class StepService:
    """The hooks of `run_steps`; a service overrides what it has (the defaults do nothing)."""

    refuse_key: str = ""  # the key a step that cannot be processed is refused on
    stamp_key: str | None = None  # the input whose stamps must not go back (None: no stamp guard)
    stamp_input: str = ""  # ... its name among the step's inputs
    asks_peers: bool = False  # holds observed cells: a first step without stored state asks a peer

    def fresh(self) -> Any:
        """The state before the first step: ``step(k, ...)``, ``replay(k, record)``, ``cache``, and
        ``state()`` / ``restore(state)`` (its snapshot as plain data, services/runtime/checkpoint.py)."""
        raise NotImplementedError

    def declare(self, node: Node, state: Any, *, realtime: bool) -> StepJoiner | NewestInputs:
        """Declare the queryables and publishers; the step's inputs."""
        raise NotImplementedError

    def resume_stamp(self, state: Any) -> float | None:
        """The stamp of the last step the (resumed) state holds, or None."""
        return None

    def early(self, state: Any, joined: Joined) -> None:
        """The ``early`` inputs of a step not yet complete (StepJoiner(early=...))."""

    def gather(self, state: Any, joined: Joined, restored: m.ObservedSnapshot | None):
        """Complete the step's inputs in ``joined.msgs`` before it is logged; the snapshot to restore."""
        return restored

    def record(self, msgs: dict, restored: m.ObservedSnapshot | None) -> dict:
        """What enters the state at this step (the write-ahead log's record, messages by name)."""
        return msgs | ({"restored": restored} if restored is not None else {})

    def step(self, state: Any, k: int, msgs: dict, restored: m.ObservedSnapshot | None) -> Any:
        """Step k: the output to publish."""
        raise NotImplementedError

    def publish(self, out: Any, *, duplicate: bool) -> None:
        """Publish the output of a step (``duplicate``: a resent step, answered from the cache)."""

    def open_log(self, rec: Any, setup: MissionSetup) -> None:
        """The recording is open (not called with --no-rrd)."""

    def log(self, k: int, out: Any) -> None:
        """Record step k's output (after publishing: off the critical path)."""

    def finish(self, state: Any, end: m.MissionStatus | None) -> None:
        """The mission ended (``end``: the simulator's final status) or the service was stopped."""


def run_steps(svc: StepService, config: ServiceConfig, node: Node, stop: threading.Event,
              net: NetworkSetup) -> int:
    """Run the step service ``svc`` for the mission ``net`` until it ends or ``stop`` is set."""
    setup = net.setup
    store = open_store(config.state, net.mission_id, config.name, setup)
    state, resumed = resume(store, svc.fresh(), node.log)
    inputs = svc.declare(node, state, realtime=config.realtime)
    if resumed is not None and not config.realtime:
        resume_joiner(inputs, resumed.last_step)
    end = node.latest(node.keys.sim_status, m.MissionStatus, history=True)
    node.announce()

    rec = open_service_recording(
        config, net.mission_id, resumed_at=resumed.last_step if resumed is not None else None,
        mission=setup.cfg,
    )
    if rec is not None:
        svc.open_log(rec, setup)
    ask_peers = svc.asks_peers and resumed is None  # a service without stored state asks a peer
    stamps = stamp_guard(realtime=config.realtime)
    last_stamp = svc.resume_stamp(state)
    if last_stamp is not None:
        stamps.accept(last_stamp, time.monotonic())

    while not stop.is_set() and end.peek() is None:
        joined = inputs.next(WAIT_S, stop=stop)
        if joined is None:
            continue
        k, msgs = joined.step, joined.msgs
        if joined.early:
            svc.early(state, joined)
            continue
        compute_s = None
        if joined.duplicate:
            out = state.cache.get(k)
        else:
            stamp_s = msgs[svc.stamp_input].stamp_s if svc.stamp_key is not None else None
            if stamp_s is not None:
                why = stamps.why_not(stamp_s, time.monotonic())
                if why is not None:
                    refuse_step(node, inputs, svc.stamp_key, k, why)
                    continue
            restored = None
            if ask_peers:  # on the first step: every peer's queryable is declared by then
                ask_peers = False
                restored = fetch_snapshot(node, setup.target.shape, timeout_s=1.0)
            restored = svc.gather(state, joined, restored)
            t0 = time.perf_counter()
            if store is not None:  # write-ahead: what enters the state at step k, before it does
                store.log_step(k, pack_messages(svc.record(msgs, restored)))
            try:
                out = svc.step(state, k, msgs, restored)
            except Exception as exc:  # a message no rule foresaw: refused, the service goes on
                why = f"cannot be processed ({type(exc).__name__}: {exc})"
                refuse_step(node, inputs, svc.refuse_key, k, why)
                continue
            if stamp_s is not None:
                stamps.accept(stamp_s, time.monotonic())
            compute_s = time.perf_counter() - t0
            if restored is not None and svc.asks_peers and state.restored_cells:
                n = state.restored_cells
                node.log(f"restored {n} observed cells from the snapshot of step {restored.step}")
        if out is None:
            continue
        svc.publish(out, duplicate=joined.duplicate)
        if rec is not None and not joined.duplicate:
            svc.log(k, out)
        if store is not None and compute_s is not None:  # after publishing: the log already holds step k
            store.step_done(k, compute_s, state.state, node.log)
    if rec is not None:
        rec.flush()
    if store is not None:
        store.close()
    svc.finish(state, end.peek())
    return 0
