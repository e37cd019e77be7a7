"""A model server's record of how long its recent requests spent in the model."""

from services.serving.server import RecentLatencies


def test_no_requests_yet_says_so():
    assert RecentLatencies().summary() == {"requests": 0}


def test_the_summary_covers_only_the_most_recent_requests():
    latencies = RecentLatencies(size=4)
    for seconds in (1.0, 1.0, 0.001, 0.002, 0.003, 0.004):  # the two slow ones leave the window
        latencies.add(seconds)
    summary = latencies.summary()
    assert summary["requests"] == 4
    assert summary["p50_ms"] == 2.5
    assert 3.9 < summary["p99_ms"] <= 4.0
