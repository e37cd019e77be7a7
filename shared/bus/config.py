"""How a process joins the bus: Zenoh mode and endpoints, as a validated dataclass."""

from __future__ import annotations

import json
from dataclasses import dataclass

MODES = ("peer", "client", "router")
DEFAULT_ROUTER_PORT = 7447


@dataclass(frozen=True)
class BusConfig:
    """Zenoh session settings. Multicast scouting is off unless asked for: discovery goes
    through explicit endpoints (a router, or peers' listen addresses), which is what works
    across hosts and keeps parallel test runs apart."""

    # Zenoh role: "peer" (talks directly to other peers, learns them via the router), "client"
    # (everything through a router), or "router" (routes for others).
    mode: str = "peer"
    # Endpoints to connect to at start, e.g. ("tcp/10.0.0.5:7447",): the router of the stack.
    connect: tuple[str, ...] = ()
    # Endpoints to listen on, e.g. ("tcp/0.0.0.0:7447",); empty = Zenoh's default for the mode.
    listen: tuple[str, ...] = ()
    # Enable UDP multicast scouting (LAN auto-discovery). Off by default: explicit is reproducible.
    multicast: bool = False
    # Let Zenoh move large payloads through shared memory between processes on one host.
    shared_memory: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"bus mode {self.mode!r} must be one of {MODES}")
        for endpoint in (*self.connect, *self.listen):
            if not isinstance(endpoint, str) or "/" not in endpoint:
                raise ValueError(f"endpoint {endpoint!r} must look like 'tcp/<host>:<port>'")
        if self.mode == "client" and not self.connect:
            raise ValueError("bus mode 'client' needs at least one --connect endpoint (the router)")

    def to_json5_items(self) -> dict[str, str]:
        """The Zenoh config entries this config sets (path -> JSON5 value)."""
        items = {
            "mode": json.dumps(self.mode),
            "scouting/multicast/enabled": json.dumps(self.multicast),
            "transport/shared_memory/enabled": json.dumps(self.shared_memory),
        }
        if self.connect:
            items["connect/endpoints"] = json.dumps(list(self.connect))
        if self.listen:
            items["listen/endpoints"] = json.dumps(list(self.listen))
        return items


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def parse_endpoints(value: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Accept "a,b" or a list; used by CLI flags."""
    if isinstance(value, str):
        return tuple(v.strip() for v in value.split(",") if v.strip())
    return tuple(value)


__all__ = ["BusConfig", "MODES", "DEFAULT_ROUTER_PORT", "loopback_endpoint", "parse_endpoints"]
