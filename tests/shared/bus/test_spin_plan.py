"""When a caller spins before it blocks on its inbox: only while its server has been answering fast."""

from shared.bus import rpc


def test_a_new_caller_spins_first():
    assert rpc._SpinPlan().spin_until(10.0) == 10.0 + rpc.SPIN_S


def test_a_slow_server_is_waited_for_by_blocking_at_once():
    plan = rpc._SpinPlan()
    for elapsed in (0.0019, 0.0015, 0.0030):  # a model call
        plan.replied(elapsed)
    assert plan.spin_until(10.0) == 0.0


def test_the_plan_follows_recent_calls_only():
    plan = rpc._SpinPlan()
    plan.replied(0.0003)
    assert plan.spin_until(0.0) == rpc.SPIN_S
    for _ in range(rpc.RECENT_CALLS):
        plan.replied(0.002)  # the fast call has left the window
    assert plan.spin_until(0.0) == 0.0


def test_an_inbox_returns_what_was_put_and_none_when_the_time_is_up():
    inbox = rpc._Inbox()
    inbox._queue.put("reply")
    assert inbox.get(until=0.0, spin_until=float("inf")) == "reply"
    assert inbox.get(until=0.0) is None  # nothing left, no time left: no wait
