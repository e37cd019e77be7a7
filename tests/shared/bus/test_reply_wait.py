"""How a caller waits for its reply: spin for fast calls, doze through the known part of slow ones."""

import pytest

from shared.bus import rpc


@pytest.fixture
def waits(monkeypatch):
    """Record what a pause does instead of doing it: ('sleep', seconds) or ('yield', None)."""
    done = []
    monkeypatch.setattr(rpc.time, "sleep", lambda seconds: done.append(("sleep", seconds)))
    monkeypatch.setattr(rpc.os, "sched_yield", lambda: done.append(("yield", None)))
    return done


def test_a_new_caller_spins_then_polls(waits):
    wait = rpc._ReplyWait()
    wait.pause(0.0)
    wait.pause(rpc.SPIN_S + 1e-4)
    assert waits == [("yield", None), ("sleep", rpc.POLL_S)]


def test_a_fast_server_is_never_dozed_on(waits):
    wait = rpc._ReplyWait()
    for _ in range(3):
        wait.replied(0.0003)  # a 0.3 ms round trip: less than a sleep's overshoot to save
    wait.pause(0.0)
    assert waits == [("yield", None)]


def test_a_slow_call_dozes_until_just_before_its_fastest_recent_reply(waits):
    wait = rpc._ReplyWait()
    for elapsed in (0.0019, 0.0015, 0.0030):
        wait.replied(elapsed)
    doze = 0.0015 - rpc.DOZE_MARGIN_S
    wait.pause(0.0)
    wait.pause(doze)  # doze over: spin, as a reply is now due
    wait.pause(doze + rpc.DOZED_SPIN_S + 1e-4)  # late reply: poll without burning the core
    assert waits[0] == ("sleep", pytest.approx(doze))
    assert waits[1:] == [("yield", None), ("sleep", rpc.POLL_S)]


def test_a_long_doze_sleeps_in_steps_so_liveness_checks_run(waits):
    wait = rpc._ReplyWait()
    wait.replied(30.0)  # e.g. a training request
    wait.pause(1.0)
    assert waits == [("sleep", rpc.DOZE_STEP_S)]
    assert rpc.DOZE_STEP_S <= rpc.LIVENESS_POLL_S


def test_the_plan_follows_recent_calls_only(waits):
    wait = rpc._ReplyWait()
    wait.replied(0.0003)
    for _ in range(rpc.RECENT_CALLS):
        wait.replied(0.002)  # the fast call has left the window
    wait.pause(0.0)
    assert waits == [("sleep", pytest.approx(0.002 - rpc.DOZE_MARGIN_S))]
