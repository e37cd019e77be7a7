"""Random draws a shared service makes for its robots, one seeded stream per robot.

A model server draws the initial noise of requests that bring none from it, the sim-truth judge its
emulated mistakes.

A flow model's chunk (or value estimate) is a function of its observation and its initial noise. A server
that drew every request's noise from one generator would hand it out in arrival order, and with several
robots that order is a race: a run on two robots would differ from its rerun even with identical
observations. A robot's requests to one service come one at a time (it waits for a chunk before asking
again), so a stream per robot, seeded by the model's ``noise_seed`` and the robot's id, gives each request
the same noise whatever the other robots do. Together with fixed-size batches (``Batcher(pad=True)``: a
row's float rounding then does not depend on its neighbours) a multi-robot run repeats to the bit.
"""

from __future__ import annotations

import threading
import zlib

import numpy as np


class RobotStreams:
    """One generator per key (a robot id), all derived from ``seed``; safe to draw from several threads."""

    def __init__(self, seed: int):
        self.seed = int(seed)
        self._streams: dict[str, np.random.Generator] = {}
        self._lock = threading.Lock()

    def _stream(self, key: str) -> np.random.Generator:
        stream = self._streams.get(key)
        if stream is None:
            # crc32, not hash(): Python's string hash changes with every interpreter (PYTHONHASHSEED).
            sequence = np.random.SeedSequence([self.seed, zlib.crc32(key.encode("utf-8"))])
            stream = self._streams[key] = np.random.default_rng(sequence)
        return stream

    def normal(self, key: str, shape: tuple[int, ...]) -> np.ndarray:
        """The next standard-normal float32 ``shape`` of ``key``'s stream."""
        with self._lock:
            return self._stream(key).standard_normal(shape, dtype=np.float32)

    def uniform(self, key: str, count: int) -> np.ndarray:
        """The next ``count`` uniform draws in [0, 1) of ``key``'s stream."""
        with self._lock:
            return self._stream(key).random(count)
