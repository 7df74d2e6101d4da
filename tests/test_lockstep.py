"""StepJoiner: the inputs of a step joined from several queues, fed from other threads."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from hypothesis import given, settings
from hypothesis import strategies as st

from common.message_rules import StepWindow
from services.runtime import Queue
from services.runtime.lockstep import StepJoiner


@dataclass(frozen=True)
class Msg:
    step: int
    tag: str


def queues():
    return {n: Queue(f"k/{n}", Msg, maxlen=64, full_wait_s=0.0, log=lambda _: None) for n in ("a", "b")}


def test_a_step_is_returned_once_all_its_inputs_arrived_from_other_threads():
    qs = queues()
    joiner = StepJoiner(qs)
    qs["a"]._offer(Msg(0, "a"))
    assert joiner.next(0.05) is None  # b of step 0 missing: the deadline passes
    feeder = threading.Thread(target=lambda: (qs["b"]._offer(Msg(0, "b")), qs["a"]._offer(Msg(1, "a")),
                                              qs["b"]._offer(Msg(1, "b"))))
    feeder.start()
    first = joiner.next(5.0)
    second = joiner.next(5.0)
    feeder.join()
    assert (first.step, first.msgs["a"].tag, first.msgs["b"].tag, first.duplicate) == (0, "a", "b", False)
    assert (second.step, second.duplicate) == (1, False)
    assert joiner.last_step == 1


def test_inputs_arriving_out_of_order_and_a_resent_step():
    qs = queues()
    joiner = StepJoiner(qs)
    for s in (1, 0):
        qs["b"]._offer(Msg(s, "b"))
    for s in (1, 0):
        qs["a"]._offer(Msg(s, "a"))
    assert [joiner.next(1.0).step for _ in range(2)] == [0, 1]
    qs["b"]._offer(Msg(2, "b"))
    qs["a"]._offer(Msg(2, "a"))
    assert joiner.next(1.0).step == 2
    qs["a"]._offer(Msg(1, "a"))
    qs["b"]._offer(Msg(1, "b"))  # step 1 resent: reported as a duplicate
    again = joiner.next(1.0)
    assert again.step == 1 and again.duplicate


def test_stop_ends_the_wait():
    qs = queues()
    joiner = StepJoiner(qs)
    stop = threading.Event()
    threading.Timer(0.1, stop.set).start()
    t0 = time.monotonic()
    assert joiner.next(30.0, stop=stop) is None
    assert time.monotonic() - t0 < 5.0


def three_queues():
    return {n: Queue(f"k/{n}", Msg, maxlen=64, full_wait_s=0.0, log=lambda _: None) for n in ("a", "b", "c")}


def test_early_inputs_are_handed_out_once_ahead_and_stay_for_the_full_step():
    qs = three_queues()
    joiner = StepJoiner(qs, early=("a", "b"))
    qs["a"]._offer(Msg(0, "a"))
    assert joiner.next(0.05) is None  # b missing: neither early nor complete
    threading.Thread(target=qs["b"]._offer, args=(Msg(0, "b"),)).start()
    ahead = joiner.next(5.0)  # woken by the other thread once a and b of step 0 are in
    assert (ahead.step, ahead.early, sorted(ahead.msgs)) == (0, True, ["a", "b"])
    assert joiner.next(0.05) is None  # handed out once; c still missing
    qs["c"]._offer(Msg(0, "c"))
    full = joiner.next(1.0)
    assert (full.step, full.early, full.duplicate) == (0, False, False)
    assert [full.msgs[n].tag for n in "abc"] == ["a", "b", "c"]  # the early inputs were kept for it
    for n in "abc":  # a step that completes at once is never handed out early
        qs[n]._offer(Msg(1, n))
    assert (joiner.next(1.0).early, joiner.last_step) == (False, 1)


def test_optional_inputs_join_a_step_when_present():
    qs = three_queues()
    joiner = StepJoiner(qs, required=("a", "b"), early=("c",))
    qs["a"]._offer(Msg(0, "a"))
    qs["b"]._offer(Msg(0, "b"))
    plain = joiner.next(1.0)  # complete without c
    assert plain.step == 0 and "c" not in plain.msgs and not plain.early
    qs["c"]._offer(Msg(1, "c"))
    assert joiner.next(1.0).early  # c alone, ahead of step 1
    qs["a"]._offer(Msg(1, "a"))
    qs["b"]._offer(Msg(1, "b"))
    full = joiner.next(1.0)
    assert full.step == 1 and full.msgs["c"].tag == "c"
    qs["c"]._offer(Msg(0, "c"))  # early inputs of a step already done are not handed out
    assert joiner.next(0.05) is None


def test_required_and_early_must_name_queues():
    import pytest

    with pytest.raises(ValueError):
        StepJoiner(three_queues(), early=("z",))
    with pytest.raises(ValueError):
        StepJoiner(three_queues(), required=())


# -- the step window (issue 18): one stray step never moves the joiner ----------------------------
def _rejecting(**kw):
    qs = queues()
    refused: list[tuple[str, str]] = []
    return qs, StepJoiner(qs, on_reject=lambda key, why: refused.append((key, why)), **kw), refused


def _offer_step(qs, step, tag="x"):
    for n in qs:
        qs[n]._offer(Msg(step, tag))


def test_a_step_far_ahead_is_refused_and_the_real_steps_go_on():
    qs, joiner, refused = _rejecting(max_step=1000)
    _offer_step(qs, 0)
    assert joiner.next(1.0).step == 0
    _offer_step(qs, 2**62, "attack")  # beyond the mission
    _offer_step(qs, 5, "attack")  # within the mission, but not the next step
    _offer_step(qs, 1)
    got = joiner.next(1.0)
    assert (got.step, got.duplicate, got.msgs["a"].tag) == (1, False, "x")
    assert joiner.next(0.05) is None  # the refused steps are gone, not waiting
    assert len(refused) == 4 and all(key.startswith("k/") for key, _ in refused)
    assert any("beyond the mission" in why for _, why in refused)
    assert any("ahead of the next step 1" in why for _, why in refused)


def test_a_step_ahead_held_before_the_first_step_is_dropped_once_the_mission_starts():
    qs, joiner, refused = _rejecting(max_step=1000)
    _offer_step(qs, 7, "attack")  # before the first real step: the window is still open
    _offer_step(qs, 0)
    assert joiner.next(1.0).step == 0
    _offer_step(qs, 1)
    assert joiner.next(1.0).step == 1  # not 7
    assert refused and "ahead of the next step" in refused[0][1]


def test_the_first_message_of_a_step_wins_and_a_retracted_step_is_taken_again():
    qs, joiner, _ = _rejecting()
    qs["a"]._offer(Msg(0, "first"))
    qs["a"]._offer(Msg(0, "second"))
    qs["b"]._offer(Msg(0, "b"))
    got = joiner.next(1.0)
    assert got.msgs["a"].tag == "first"
    joiner.retract(0)  # the service refused it: the resent step is new again
    _offer_step(qs, 0, "resent")
    again = joiner.next(1.0)
    assert (again.step, again.duplicate, again.msgs["a"].tag) == (0, False, "resent")


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.integers(min_value=0, max_value=2**63 - 1), min_size=0, max_size=12),
    n_real=st.integers(min_value=1, max_value=6),
)
def test_stray_steps_never_change_the_steps_processed(steps, n_real):
    """Property: whatever steps a stray sender interleaves, the joiner hands out the real steps
    0..n-1 in order, each once, with the real messages (the first of each step). A stray of the
    very next step that comes before the real one is the one message it cannot tell apart: only
    the router's access control stops that one (docs/reliability.md)."""
    qs, joiner, _ = _rejecting(max_step=100)
    out = []
    for k in range(n_real):
        _offer_step(qs, k, "real")
        for s in steps:  # after the real step of k: stray messages of any step but the next
            if s != k + 1:
                _offer_step(qs, s, "stray")
        got = joiner.next(1.0)
        while got is not None and got.duplicate:
            got = joiner.next(0.0)
        assert got is not None
        out.append((got.step, got.msgs["a"].tag, got.msgs["b"].tag))
    assert out == [(k, "real", "real") for k in range(n_real)]


@given(last=st.integers(min_value=-1, max_value=10**6), step=st.integers(min_value=0, max_value=2**63 - 1))
def test_the_window_accepts_only_the_next_step_or_a_recent_repeat(last, step):
    w = StepWindow(max_step=10**6, keep=64, last=last)
    ok = w.why_not(step) is None
    if step > 10**6:
        assert not ok
    elif last < 0:
        assert ok
    else:
        assert ok == (last - 64 <= step <= last + 1)
