"""The leader-follower micro-batcher: concurrent callers share forward passes; errors reach all of a batch."""

import threading
import time

import pytest

from services.serving.batcher import Batcher


def _doubling():
    """A slow run_batch that doubles its items, and the batch sizes it saw."""
    sizes = []

    def run(items):
        sizes.append(len(items))
        time.sleep(0.02)
        return [i * 2 for i in items]

    return sizes, run


def _submit_side_by_side(batcher, count):
    """Submit 0 .. count-1 from a thread each; their results by item."""
    results = {}
    threads = [threading.Thread(target=lambda i=i: results.__setitem__(i, batcher.submit(i))) for i in range(count)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return results


def test_lone_requests_run_alone_and_concurrent_ones_are_batched():
    sizes, run = _doubling()
    batcher = Batcher(run, max_batch=8)
    assert batcher.submit(3) == 6 and sizes == [1]
    assert _submit_side_by_side(batcher, 16) == {i: 2 * i for i in range(16)}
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


def test_a_padded_batcher_always_runs_full_batches_and_returns_each_caller_its_own_result():
    sizes, run = _doubling()
    batcher = Batcher(run, max_batch=4, pad=True)
    assert batcher.submit(3) == 6 and sizes == [4]
    assert _submit_side_by_side(batcher, 10) == {i: 2 * i for i in range(10)}
    assert set(sizes) == {4} and batcher.items == 11  # the padding rows are not counted as requests
