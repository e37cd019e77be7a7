"""A caller's inbox: it blocks until its reply comes, and returns in time for the liveliness check."""

import threading
import time

from shared.bus import rpc


def test_an_inbox_returns_what_was_put_and_none_when_the_time_is_up():
    inbox = rpc._Inbox()
    inbox._queue.put("reply")
    assert inbox.get(until=0.0) == "reply"
    assert inbox.get(until=0.0) is None  # nothing left, no time left: no wait


def test_a_reply_wakes_the_blocked_caller_at_once():
    inbox = rpc._Inbox()
    now = time.monotonic()
    threading.Timer(0.01, inbox._queue.put, ("reply",)).start()
    assert inbox.get(until=now + 5.0) == "reply"
    assert time.monotonic() - now < 0.5


def test_a_wait_returns_for_the_liveliness_check():
    inbox = rpc._Inbox()
    now = time.monotonic()
    assert inbox.get(until=now + 5.0) is None
    waited = time.monotonic() - now
    assert 0.9 * rpc.LIVENESS_POLL_S <= waited < rpc.LIVENESS_POLL_S + 0.2  # it blocked, then came back
