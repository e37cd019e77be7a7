"""skillshot's message bus over Eclipse Zenoh (the only package that imports zenoh)."""

from shared.bus.config import DEFAULT_ROUTER_PORT, BusConfig, loopback_endpoint, parse_endpoints
from shared.bus.rpc import Client, QueryClient, StreamClient
from shared.bus.session import (
    DEFAULT_TIMEOUT_S,
    Bus,
    LatchedPublisher,
    Publisher,
    Subscription,
)

__all__ = [
    "Bus", "BusConfig", "Client", "QueryClient", "StreamClient", "DEFAULT_ROUTER_PORT", "DEFAULT_TIMEOUT_S", "LatchedPublisher",
    "Publisher", "Subscription", "loopback_endpoint", "parse_endpoints",
]
