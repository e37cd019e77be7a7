"""Loopback ports for a stack, a benchmark or a test to listen on."""

from __future__ import annotations

import random
import socket
from pathlib import Path

EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
LINUX_DEFAULT_EPHEMERAL = (32768, 60999)  # also below macOS's (49152-65535), so the choice below holds there
LOWEST_PORT = 10_000  # below: well-known and registered services more often listen


def ephemeral_range() -> tuple[int, int]:
    """The ports the kernel hands out as the source port of an outgoing connection (and for ``bind(0)``)."""
    try:
        low, high = (int(n) for n in EPHEMERAL_RANGE_FILE.read_text().split())
    except (OSError, ValueError):
        return LINUX_DEFAULT_EPHEMERAL
    return low, high


def free_port(host: str = "127.0.0.1", attempts: int = 200) -> int:
    """A TCP port on ``host`` that nothing is bound to now, outside the ephemeral range.

    ``bind(0)`` would return an ephemeral port, and a peer that dials such a port before its listener is up
    (Zenoh retries its ``connect`` endpoints) can be given that same port as its own source port: on loopback
    the connection then reaches itself (TCP simultaneous open) and holds the port, and the listener fails with
    "Address already in use". A port outside the range is never a source port. Raises ``OSError`` if none of
    ``attempts`` random candidates is free.
    """
    low, high = ephemeral_range()
    candidates = range(LOWEST_PORT, low) if low - LOWEST_PORT >= 1000 else range(high + 1, 65_536)
    if not candidates:
        raise OSError(f"no port outside the ephemeral range {low}-{high} to choose from")
    chooser = random.SystemRandom()  # independent of the seeded global generator that tests and training use
    for _ in range(attempts):
        port = chooser.choice(candidates)
        with socket.socket() as probe:
            try:
                probe.bind((host, port))
            except OSError:
                continue
        return port
    raise OSError(f"no free port on {host} in {candidates.start}-{candidates.stop - 1} after {attempts} tries")
