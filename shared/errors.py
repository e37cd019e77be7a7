"""The error types that cross skillshot's process boundaries.

Every failure a caller can act on has one type here, so a shooter can tell "the policy
server is gone" (:class:`ServiceUnavailable`) from "my observation was malformed"
(:class:`WireError`) from "the server's handler raised" (:class:`RemoteError`).
"""

from __future__ import annotations


class SkillshotError(Exception):
    """Base of every error skillshot raises on purpose."""


class WireError(SkillshotError, ValueError):
    """A payload could not be decoded or failed validation.

    ``field`` is the dotted path of the offending field (``"cameras.front"``) or ``None``
    when the payload as a whole is bad (truncated, not msgpack, unknown message type).
    """

    def __init__(self, problem: str, field: str | None = None):
        self.problem = problem
        self.field = field
        super().__init__(f"{field}: {problem}" if field else problem)


class BusError(SkillshotError):
    """Base of errors raised by the message bus."""


class ServiceUnavailable(BusError):
    """No live server answered at ``key`` (never started, crashed, or unreachable)."""

    def __init__(self, key: str, service: str, detail: str = ""):
        self.key = key
        self.service = service
        msg = f"no {service} service answered at {key!r}"
        super().__init__(f"{msg}: {detail}" if detail else msg)


class RequestTimeout(BusError):
    """A server exists at ``key`` but gave no reply within ``timeout`` seconds."""

    def __init__(self, key: str, service: str, timeout: float):
        self.key = key
        self.service = service
        self.timeout = timeout
        super().__init__(f"{service} service at {key!r} gave no reply within {timeout:.3g} s")


class RemoteError(BusError):
    """The server's handler failed; ``kind`` is its exception type, ``field`` set for wire errors."""

    def __init__(self, service: str, kind: str, message: str, field: str | None = None):
        self.service = service
        self.kind = kind
        self.remote_message = message
        self.field = field
        super().__init__(f"{service} service failed with {kind}: {message}")


class StreamOverflow(BusError):
    """A lossless subscription's bounded queue filled up: the consumer is too slow."""

    def __init__(self, key: str, capacity: int):
        self.key = key
        self.capacity = capacity
        super().__init__(
            f"lossless stream {key!r} overflowed its queue of {capacity} messages: "
            "the consumer cannot keep up and samples would be lost"
        )
