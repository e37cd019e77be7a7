"""Micro-batching: concurrent requests from several robots become one forward pass.

No batching thread: the first caller to find the model idle becomes the leader, takes every
waiting request (up to ``max_batch``, its own first in line), runs ``run_batch`` on its own
thread and hands the others their results. A lone request therefore pays no thread hand-off;
requests that arrive while a batch runs wait, and the next leader takes them together. An
exception in a batch goes to every caller of that batch; callers validate their own request
before submitting, so one malformed request cannot fail its neighbours.

With ``pad`` every batch runs at ``max_batch`` rows, the missing ones copies of its last request:
matrix kernels round a row differently by batch size (and on some sizes by its neighbours), so only
a fixed size makes a request's result independent of what shared its batch.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from typing import Generic, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class Batcher(Generic[T, R]):
    def __init__(self, run_batch: Callable[[Sequence[T]], Sequence[R]], max_batch: int = 8, name: str = "batcher",
                 pad: bool = False):
        if max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch}")
        self.run_batch, self.max_batch, self.name, self.pad = run_batch, max_batch, name, pad
        self._waiting: deque[tuple[T, Future]] = deque()
        self._changed = threading.Condition()
        self._busy = False
        self.batches = 0
        self.items = 0

    def submit(self, item: T, timeout: float | None = None) -> R:
        future: Future = Future()
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._changed:
            self._waiting.append((item, future))
        while not future.done():
            with self._changed:
                while self._busy and not future.done():
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        raise TimeoutError(f"{self.name}: no result within {timeout} s")
                    self._changed.wait(remaining)
                if future.done():
                    break
                self._busy = True
                batch = [self._waiting.popleft() for _ in range(min(self.max_batch, len(self._waiting)))]
            try:
                self._run(batch)
            finally:
                with self._changed:
                    self._busy = False
                    self._changed.notify_all()
        return future.result()

    def _run(self, batch: list[tuple[T, Future]]) -> None:
        items = [item for item, _ in batch]
        rows = items + [items[-1]] * (self.max_batch - len(items)) if self.pad else items
        try:
            results = self.run_batch(rows)
            if len(results) != len(rows):
                raise RuntimeError(f"batch of {len(rows)} produced {len(results)} results")
        except BaseException as exc:  # noqa: BLE001 - every waiting caller must learn of it
            for _, future in batch:
                future.set_exception(exc)
            return
        self.batches += 1
        self.items += len(items)
        for (_, future), result in zip(batch, results[: len(items)], strict=True):
            future.set_result(result)

    def close(self) -> None:
        """Nothing to stop: batches run on the callers' threads."""

    @property
    def mean_batch(self) -> float:
        return self.items / self.batches if self.batches else 0.0
