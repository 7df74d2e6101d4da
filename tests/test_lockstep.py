"""StepJoiner: the inputs of a step joined from several queues, fed from other threads."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from services.lockstep import StepJoiner
from services.runtime import Queue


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
    for s in (2, 0, 1):
        qs["b"]._offer(Msg(s, "b"))
    for s in (1, 0, 2):
        qs["a"]._offer(Msg(s, "a"))
    assert [joiner.next(1.0).step for _ in range(3)] == [0, 1, 2]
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
