"""When a caller spins on its inbox: from the start while its server answers fast, else around the
time its reply is due."""

import threading
import time

import pytest

from shared.bus import rpc


def test_a_new_caller_spins_first():
    assert rpc._SpinPlan().spin(10.0) == (10.0, 10.0 + rpc.SPIN_S)


def test_a_slow_server_is_waited_for_until_just_before_its_fastest_recent_reply():
    plan = rpc._SpinPlan()
    for elapsed in (0.0019, 0.0015, 0.0030):  # a model call
        plan.replied(elapsed)
    spin_from, spin_until = plan.spin(10.0)
    assert spin_from == pytest.approx(10.0 + 0.0015 - rpc.SPIN_LEAD_S)
    assert spin_until == pytest.approx(spin_from + rpc.SPIN_S)


def test_the_plan_follows_recent_calls_only():
    plan = rpc._SpinPlan()
    plan.replied(0.0003)
    assert plan.spin(0.0) == (0.0, rpc.SPIN_S)
    for _ in range(rpc.RECENT_CALLS):
        plan.replied(0.002)  # the fast call has left the window
    assert plan.spin(0.0)[0] == pytest.approx(0.002 - rpc.SPIN_LEAD_S)


def test_an_inbox_returns_what_was_put_and_none_when_the_time_is_up():
    inbox = rpc._Inbox()
    inbox._queue.put("reply")
    assert inbox.get(until=0.0, spin=(0.0, float("inf"))) == "reply"
    assert inbox.get(until=0.0) is None  # nothing left, no time left: no wait


def test_a_reply_that_comes_before_the_spin_is_due_wakes_the_blocked_caller():
    inbox = rpc._Inbox()
    now = time.monotonic()
    threading.Timer(0.01, inbox._queue.put, ("early",)).start()
    assert inbox.get(until=now + 5.0, spin=(now + 1.0, now + 1.0 + rpc.SPIN_S)) == "early"
    assert time.monotonic() - now < 0.5


def test_a_wait_before_the_spin_still_returns_for_the_liveliness_check():
    inbox = rpc._Inbox()
    now = time.monotonic()
    assert inbox.get(until=now + 5.0, spin=(now + 1.0, now + 1.0 + rpc.SPIN_S)) is None
    assert time.monotonic() - now < rpc.LIVENESS_POLL_S + 0.2
