"""StopSignal: a stop signal wakes the main thread without a lock in the handler."""

import os
import signal
import subprocess
import sys
import threading
import time

from shared.signals import StopSignal


def test_no_signal_means_the_wait_times_out():
    with StopSignal() as stop:
        started = time.monotonic()
        assert stop.wait(0.3) is False
        assert 0.25 < time.monotonic() - started < 2.0 and stop.received is None


def test_closing_without_a_signal_restores_the_previous_handlers():
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with StopSignal():
        assert signal.getsignal(signal.SIGTERM) is not before[0]
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_a_signal_from_another_thread_wakes_the_wait_and_later_ones_are_absorbed():
    before = signal.getsignal(signal.SIGTERM)
    try:
        with StopSignal() as stop:
            threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGTERM)).start()
            started = time.monotonic()
            assert stop.wait(10.0) is True
            assert stop.received == signal.SIGTERM and time.monotonic() - started < 2.0
            assert stop.wait(0) is True  # it stays received
        os.kill(os.getpid(), signal.SIGTERM)  # after close: absorbed, not this process's death
        time.sleep(0.1)
        assert stop.received == signal.SIGTERM
    finally:
        signal.signal(signal.SIGTERM, before)


def test_the_backstop_ends_a_process_whose_shutdown_hangs(tmp_path):
    script = tmp_path / "hangs.py"
    script.write_text(
        "import os, signal, sys, time\n"
        f"sys.path.insert(0, {os.getcwd()!r})\n"
        "from shared.signals import StopSignal\n"
        "stop = StopSignal(backstop_s=1)\n"
        "print('ready', flush=True)\n"
        "stop.wait()\n"
        "print('stopping', flush=True)\n"
        "while True:\n"
        "    time.sleep(1)  # a shutdown that never ends\n")
    child = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        child.send_signal(signal.SIGTERM)
        assert child.stdout.readline().strip() == "stopping"
        assert child.wait(timeout=10) == -signal.SIGALRM
    finally:
        child.kill()
        child.wait()
