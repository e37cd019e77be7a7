"""Micro-batching: concurrent requests from several robots become one forward pass.

Callers block in :meth:`Batcher.submit`; one worker thread takes the first waiting item, lingers
up to ``linger_s`` for more (never past ``max_batch``), and runs ``run_batch`` on them all. An
exception in a batch goes to every caller of that batch; callers validate their own request
before submitting, so one malformed request cannot fail its neighbours.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from typing import Generic, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class Batcher(Generic[T, R]):
    def __init__(self, run_batch: Callable[[Sequence[T]], Sequence[R]], max_batch: int = 8,
                 linger_s: float = 0.0005, name: str = "batcher"):
        if max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch}")
        self.run_batch, self.max_batch, self.linger_s = run_batch, max_batch, linger_s
        self._queue: queue.SimpleQueue[tuple[T, Future]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self.batches = 0
        self.items = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, item: T, timeout: float | None = None) -> R:
        future: Future = Future()
        self._queue.put((item, future))
        return future.result(timeout=timeout)

    def _take(self) -> list[tuple[T, Future]]:
        try:
            batch = [self._queue.get(timeout=0.1)]
        except queue.Empty:
            return []
        deadline = time.monotonic() + self.linger_s
        while len(batch) < self.max_batch:
            try:
                batch.append(self._queue.get_nowait())
            except queue.Empty:
                if time.monotonic() >= deadline:
                    break
                time.sleep(0)  # yield: lets a request arriving right now join this batch
        return batch

    def _run(self) -> None:
        while not self._stop.is_set():
            batch = self._take()
            if not batch:
                continue
            items = [item for item, _ in batch]
            try:
                results = self.run_batch(items)
                if len(results) != len(items):
                    raise RuntimeError(f"batch of {len(items)} produced {len(results)} results")
            except BaseException as exc:  # noqa: BLE001 - every waiting caller must learn of it
                for _, future in batch:
                    future.set_exception(exc)
                continue
            self.batches += 1
            self.items += len(items)
            for (_, future), result in zip(batch, results, strict=True):
                future.set_result(result)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    @property
    def mean_batch(self) -> float:
        return self.items / self.batches if self.batches else 0.0
