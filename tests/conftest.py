"""Fixtures shared by every test: unique run ids, free loopback ports, child processes."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from shared.ports import free_port

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def run_id() -> str:
    """A run id no other test (or parallel CI job) uses: keys never cross."""
    return f"t{uuid.uuid4().hex[:12]}"


@pytest.fixture
def port() -> int:
    return free_port()


class Processes:
    """Children started by a test; all are killed at teardown, whatever happened.

    Each child's output is read by a thread into ``output[proc.pid]`` so a test can wait for
    a line without blocking on a pipe.
    """

    def __init__(self) -> None:
        self.children: list[subprocess.Popen] = []
        self.output: dict[int, list[str]] = {}
        self._changed = threading.Condition()

    def start(self, *args: str, **kwargs) -> subprocess.Popen:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **kwargs.pop("env", {})}
        proc = subprocess.Popen([sys.executable, *args], cwd=REPO, env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, **kwargs)
        self.children.append(proc)
        self.output[proc.pid] = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()
        return proc

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            with self._changed:
                self.output[proc.pid].append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def text(self, proc: subprocess.Popen) -> str:
        with self._changed:
            return "".join(self.output[proc.pid])

    def wait_for_line(self, proc: subprocess.Popen, needle: str, timeout: float = 20.0) -> str:
        """Wait until the child printed a line containing ``needle``; fail with its output if not."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for line in self.output[proc.pid]:
                    if needle in line:
                        return line
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (proc.poll() is not None and not self._changed.wait(0.2)):
                    break
                self._changed.wait(min(remaining, 0.2))
        raise AssertionError(f"{needle!r} not printed within {timeout} s; output:\n{self.text(proc)}")

    def service(self, module: str, run_id: str, port: int, *args: str, timeout: float = 90.0) -> subprocess.Popen:
        """Start ``python -m <module>`` listening on the loopback ``port`` and wait until it is live."""
        proc = self.start("-m", module, "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}", *args)
        self.wait_for_line(proc, "live on run", timeout=timeout)
        return proc

    def cleanup(self) -> None:
        for proc in self.children:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)


@pytest.fixture
def bus(run_id, port):
    """A peer Bus of this test's run connected to the loopback ``port`` (where the service under test listens)."""
    from shared.bus import Bus, BusConfig

    with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",)), run_id) as b:
        yield b


@pytest.fixture
def processes():
    procs = Processes()
    yield procs
    procs.cleanup()
