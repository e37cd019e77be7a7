"""The router: routes every other service's traffic, so services on other hosts only need
to reach this one endpoint (``--connect tcp/<router-host>:7447``)."""

from __future__ import annotations

import dataclasses
from typing import Any

from shared.bus import DEFAULT_ROUTER_PORT
from shared.service import Service, ServiceConfig, option


@dataclasses.dataclass(frozen=True)
class RouterConfig(ServiceConfig):
    """Zenoh router for a skillshot stack."""

    mode: str = option("router", "Zenoh mode; a router must run in 'router' mode")
    listen: tuple[str, ...] = option((f"tcp/0.0.0.0:{DEFAULT_ROUTER_PORT}",),
                                     "endpoints to listen on, comma-separated")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mode != "router":
            raise ValueError(f"the router service must run in mode 'router', not {self.mode!r}")
        if not self.listen:
            raise ValueError("the router needs at least one --listen endpoint")


class RouterService(Service):
    role = "router"

    def setup(self) -> None:
        """Routing is Zenoh's own work: the session opened in router mode does it."""

    def describe(self) -> dict[str, Any]:
        return {"listen": list(self.config.listen), "peers": self.bus.connected_peers()}
