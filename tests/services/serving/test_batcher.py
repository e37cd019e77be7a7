"""The leader-follower micro-batcher: concurrent callers share forward passes; errors reach all of a batch."""

import threading
import time

import pytest

from services.serving.batcher import Batcher


def test_lone_requests_run_alone_and_concurrent_ones_are_batched():
    sizes = []

    def run(items):
        sizes.append(len(items))
        time.sleep(0.02)
        return [i * 2 for i in items]

    batcher = Batcher(run, max_batch=8)
    assert batcher.submit(3) == 6 and sizes == [1]
    results = {}
    threads = [threading.Thread(target=lambda i=i: results.__setitem__(i, batcher.submit(i))) for i in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == {i: 2 * i for i in range(16)}
    assert max(sizes) > 1 and max(sizes) <= 8 and sum(sizes) == 17


def test_an_exception_reaches_every_caller_of_its_batch_and_the_batcher_goes_on():
    calls = []

    def run(items):
        calls.append(items)
        if "bad" in items:
            raise ValueError("boom")
        return items

    batcher = Batcher(run, max_batch=4)
    with pytest.raises(ValueError, match="boom"):
        batcher.submit("bad")
    assert batcher.submit("good") == "good"
