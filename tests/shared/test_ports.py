"""Listen ports outside the kernel's ephemeral range (no loopback self-connect can hold them)."""

import socket

import pytest

from shared import ports


def test_a_free_port_is_bindable_and_never_a_source_port():
    low, high = ports.ephemeral_range()
    for _ in range(20):
        port = ports.free_port()
        assert not low <= port <= high and port >= ports.LOWEST_PORT
        with socket.socket() as s:
            s.bind(("127.0.0.1", port))


def test_a_port_in_use_is_not_returned(monkeypatch):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", ports.free_port()))
        taken.listen()
        busy, free = taken.getsockname()[1], ports.free_port()
        picks = iter([busy, free])
        monkeypatch.setattr(ports.random.SystemRandom, "choice", lambda self, candidates: next(picks))
        assert ports.free_port(attempts=2) == free


def test_the_range_file_is_read_and_its_absence_falls_back(tmp_path, monkeypatch):
    custom = tmp_path / "range"
    custom.write_text("1024\t40000\n")
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE_FILE", custom)
    assert ports.ephemeral_range() == (1024, 40000)
    assert ports.free_port() > 40000  # no room below the range: chosen above it
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE_FILE", tmp_path / "missing")
    assert ports.ephemeral_range() == ports.LINUX_DEFAULT_EPHEMERAL


def test_no_free_candidate_is_an_error_naming_the_range(monkeypatch):
    class Taken(socket.socket):
        def bind(self, address):
            raise OSError("in use")

    monkeypatch.setattr(ports.socket, "socket", Taken)
    with pytest.raises(OSError, match=r"no free port on 127.0.0.1 in 10000-\d+ after 3 tries"):
        ports.free_port(attempts=3)
