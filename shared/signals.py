"""SIGINT / SIGTERM as something a main thread can wait on without deadlocking.

A Python signal handler runs on the main thread between two bytecodes, which may be inside another
run of the same handler: a handler that calls ``threading.Event.set()`` and is re-entered by a second
signal while ``set()`` holds the Event's lock waits for that lock forever (seen in CI: a sim whose
launcher died got two SIGTERMs in a row and hung for good, gdb showing ``on_signal`` -> ``set`` nested
twice). Here the handler takes no lock. The C-level handler writes the signal number to a wakeup
pipe from whichever thread the kernel picked, the main thread wakes from ``select`` on that pipe,
and the Python-level handler only flips a flag and arms ``signal.alarm``: a kernel-level backstop that
ends the process even if its shutdown later hangs where no Python code runs.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import time

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignal:
    """Catches SIGINT and SIGTERM while open (main thread only); :meth:`wait` returns once one came.

    ``backstop_s`` > 0: the first signal also arms ``alarm(backstop_s)``, whose default action ends
    the process if it is still alive by then (0: no backstop). Use as a context manager; closing
    restores the previous wakeup fd, and the previous handlers unless a stop signal came (then later
    ones are absorbed), and cancels nothing: an armed backstop stays armed, because a process that
    was told to stop must stop.
    """

    def __init__(self, backstop_s: float = 0.0):
        self.backstop_s = backstop_s
        self.received: int | None = None  # the first signal's number
        self._read, self._write = os.pipe()
        for fd in (self._read, self._write):
            os.set_blocking(fd, False)
        self._previous_fd = signal.set_wakeup_fd(self._write, warn_on_full_buffer=False)
        self._previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}

    def _on_signal(self, signum: int, _frame: object) -> None:
        if self.received is None:
            self.received = signum
            if self.backstop_s > 0:
                signal.alarm(max(1, round(self.backstop_s)))

    def wait(self, timeout: float | None = None) -> bool:
        """Whether a stop signal came, waiting up to ``timeout`` s (None: until one does)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.received is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                break
            # Short slices: the Python-level handler runs only after select returns.
            ready, _, _ = select.select([self._read], [], [], 0.2 if left is None else min(left, 0.2))
            if ready:
                with contextlib.suppress(BlockingIOError):
                    os.read(self._read, 512)
        return self.received is not None

    def close(self) -> None:
        if self._read < 0:
            return
        signal.set_wakeup_fd(self._previous_fd)
        if self.received is None:
            for sig, handler in self._previous.items():
                signal.signal(sig, handler)
        # else the handler stays, now a no-op: a process told to stop finishes its exit even if more
        # stop signals come (their default action would turn a clean exit into death by signal)
        os.close(self._read)
        os.close(self._write)
        self._read = self._write = -1

    def __enter__(self) -> StopSignal:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
