"""Request / reply over Zenoh, two ways, one contract.

:class:`QueryClient` uses Zenoh's querier/queryable: a request goes to one server even when
several serve the key (replicas), and a missing server is known at once. :class:`StreamClient`
sends the request on a pub/sub key with a correlation id in the attachment and the server
publishes the reply on a key only this client subscribes to, with ``express`` set on both
sides: fewer hand-offs between Zenoh's and Python's threads, so a lower round trip (see
``bench/bus.py``), at the price that every server on the key receives the request (use it
for keys with one server, such as a policy server).

Every server declared with :func:`serve_rpc` answers both. Failures are typed: no server →
:class:`ServiceUnavailable` (at once), no reply in time → :class:`RequestTimeout`, handler
raised or request malformed → :class:`RemoteError` (the server keeps serving).
"""

from __future__ import annotations

import itertools
import logging
import os
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any, Generic, TypeVar

import zenoh

from shared.errors import RemoteError, RequestTimeout, ServiceUnavailable, WireError
from shared.messages import ErrorReply, Message, decode, encode

log = logging.getLogger("skillshot.bus")

M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)

REQUEST_SUFFIX = "_req"
REPLY_SUFFIX = "_rep"
CLIENT_ID_BYTES = 16
LIVENESS_POLL_S = 0.05  # while waiting for a reply, how often to check the deadline and the server
MAX_REPLY_PUBLISHERS = 256  # per served key: one per client that used the stream transport


def request_key(key: str) -> str:
    return f"{key}/{REQUEST_SUFFIX}"


def reply_key(key: str, client_id: bytes) -> str:
    return f"{key}/{REPLY_SUFFIX}/{client_id.hex()}"


def _raise_if_error(message: Message, service: str) -> Message:
    if isinstance(message, ErrorReply):
        raise RemoteError(message.service or service, message.kind, message.message, message.field)
    return message


def _error_reply(service: str, exc: Exception) -> bytes:
    field = exc.field if isinstance(exc, WireError) else None
    return encode(ErrorReply(service=service, kind=type(exc).__name__, message=str(exc), field=field))


def answer(payload: bytes | None, handler: Callable[[Any], Message], request_type: type[M],
           service: str, key: str) -> tuple[bool, bytes]:
    """Run one request through ``handler``: (True, reply bytes) or (False, ErrorReply bytes)."""
    try:
        if payload is None:
            raise WireError("request has no payload")
        return True, encode(handler(decode(payload, request_type)))
    except Exception as exc:  # every failure goes back to the caller as a typed reply
        if not isinstance(exc, WireError):
            log.exception("%s handler at %s failed", service, key)
        return False, _error_reply(service, exc)


def serve_rpc(session: zenoh.Session, key: str, handler: Callable[[Any], Message], request_type: type[M],
              service: str, executor: Executor | None) -> list[Any]:
    """Declare the queryable and the stream subscriber of one server; returns what to undeclare."""
    def on_query(query: zenoh.Query) -> None:
        with query:
            payload = query.payload.to_bytes() if query.payload is not None else None
            ok, reply = answer(payload, handler, request_type, service, key)
            (query.reply(key, reply) if ok else query.reply_err(reply))

    publishers: dict[bytes, zenoh.Publisher] = {}
    lock = threading.Lock()

    def on_request(sample: zenoh.Sample) -> None:
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else b""
        if len(attachment) <= CLIENT_ID_BYTES:
            log.warning("dropping a stream request on %s without client id / correlation id", key)
            return
        client_id, correlation = attachment[:CLIENT_ID_BYTES], attachment[CLIENT_ID_BYTES:]
        _ok, reply = answer(sample.payload.to_bytes(), handler, request_type, service, key)
        with lock:
            publisher = publishers.get(client_id)
            if publisher is None:
                if len(publishers) >= MAX_REPLY_PUBLISHERS:
                    publishers.pop(next(iter(publishers))).undeclare()
                publisher = publishers[client_id] = session.declare_publisher(
                    reply_key(key, client_id), express=True, congestion_control=zenoh.CongestionControl.BLOCK)
        publisher.put(reply, attachment=correlation)

    def dispatch(fn: Callable[[Any], None]) -> Callable[[Any], None]:
        return fn if executor is None else (lambda item: executor.submit(fn, item))

    return [session.declare_queryable(key, dispatch(on_query)),
            session.declare_subscriber(request_key(key), dispatch(on_request))]


class _Inbox:
    """Where a caller's replies land: Zenoh's receive thread puts them in a queue the caller waits on.

    The reply callback runs on Zenoh's own receive thread (``indirect=False``: no hand-off to a
    Python thread of zenoh-python's) and only enqueues. The caller blocks on the queue: it wakes the
    moment the reply arrives, and every ``LIVENESS_POLL_S`` to check its deadline and its server (a
    signal handler runs then too).

    It does not spin. Earlier stops had callers poll the queue yielding the CPU for up to 2 ms around
    the time their reply was due: a spinning CPU takes its reply without a wake-up, which saved
    ~0.1 ms a call on a quiet machine. But the spinner holds a CPU that its server's and Zenoh's
    threads need for that very reply, and the shooting loop runs on a loaded machine. On this 2-core
    VM, with every service a process, a Stack-3 round's 320 shooting rollouts (two robots) collected
    in 119-135 s blocking (six runs, 300-340 Hz per robot) against 138-184 s spinning (four runs,
    interleaved; 220-293 Hz), the same rollouts to the bit; a spin kept only while it measured
    faster for its own caller got 120-167 s (four runs): the CPU a spin takes from the other
    processes is not in its own latency. With two busy processes beside it a policy call took
    4.0 ms spinning against 1.9 ms blocked. On a quiet machine ``bench/bus.py``'s stream call is
    0.25 ms blocked against 0.16-0.21 spinning, and its ratio to the websocket is within the same
    noise (1.07-1.08 against 1.04-1.22; issue 2's target of <= 1.0 missed either way).
    """

    FINAL = object()  # a finalised query: no more replies will come

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()

    def handler(self, final: bool = False) -> zenoh.handlers.Callback:
        """A Zenoh handler that delivers here (``final``: also say when the query is finalised)."""
        drop = (lambda: self._queue.put(self.FINAL)) if final else None
        return zenoh.handlers.Callback(self._queue.put, drop, indirect=False)

    def get(self, until: float) -> Any:
        """The next delivery, or None once ``LIVENESS_POLL_S`` (or the time left to ``until``) passes."""
        try:
            return self._queue.get(timeout=max(0.0, min(LIVENESS_POLL_S, until - time.monotonic())))
        except queue.Empty:
            return None


class Client(ABC, Generic[R]):
    """A typed request client for one key; declared once, reused for every call."""

    key: str
    service: str
    timeout: float

    @abstractmethod
    def call(self, request: Message) -> R:
        """Send ``request``, return the typed reply or raise a typed bus error."""

    @property
    @abstractmethod
    def available(self) -> bool:
        """Whether a server is currently declared at the key."""

    def wait_available(self, timeout: float) -> bool:
        """Poll until a server is declared at the key or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        while not self.available:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    @abstractmethod
    def close(self) -> None:
        ...


class QueryClient(Client[R]):
    """Request/reply through a Zenoh querier (one server answers, even with replicas)."""

    def __init__(self, session: zenoh.Session, key: str, reply_type: type[R], service: str, timeout: float):
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.key, self.reply_type, self.service, self.timeout = key, reply_type, service, timeout
        self._querier = session.declare_querier(
            key, target=zenoh.QueryTarget.BEST_MATCHING, timeout=timeout,
            consolidation=zenoh.ConsolidationMode.NONE,
        )

    def call(self, request: Message) -> R:
        payload = encode(request)
        inbox = _Inbox()
        started = time.monotonic()
        # Zenoh finalises every query by its own timeout; the margin only guards against a lost finalisation.
        until = started + self.timeout + LIVENESS_POLL_S
        self._querier.get(payload=payload, handler=inbox.handler(final=True))
        while (reply := inbox.get(until)) is not _Inbox.FINAL:
            if reply is None:
                if time.monotonic() >= until:
                    break
                if not self.available:
                    # The query went to a server that died before answering (a kill -9 as the query left):
                    # Zenoh would hold it to its own timeout. Notice the server is gone instead.
                    raise ServiceUnavailable(self.key, self.service, "the server went away")
                continue
            if reply.ok is not None:
                return _raise_if_error(decode(reply.ok.payload.to_bytes(), self.reply_type), self.service)
            return _raise_if_error(self._error_of(reply.err.payload.to_bytes(), started), self.service)
        if time.monotonic() - started >= 0.9 * self.timeout:
            raise RequestTimeout(self.key, self.service, self.timeout)
        # No reply well before the timeout: nothing is serving the key, or it just died.
        raise ServiceUnavailable(self.key, self.service)

    def _error_of(self, payload: bytes, started: float) -> ErrorReply:
        """An error reply is ours (an encoded ErrorReply) or Zenoh's own (e.g. its query timeout)."""
        try:
            return decode(payload, ErrorReply)
        except WireError:
            if time.monotonic() - started >= 0.9 * self.timeout:
                raise RequestTimeout(self.key, self.service, self.timeout) from None
            text = payload.decode("utf-8", errors="replace")
            return ErrorReply(service=self.service, kind="ZenohError", message=text)

    @property
    def available(self) -> bool:
        return self._querier.matching_status.matching

    def close(self) -> None:
        self._querier.undeclare()


class StreamClient(Client[R]):
    """Request/reply over pub/sub with correlation ids and express delivery (lowest latency).

    Replies land in the caller's :class:`_Inbox` (a direct callback on Zenoh's receive thread).
    No better in interleaved A/B runs on the machine of an earlier stop (same p50 within noise,
    0.37-0.47 ms): server callbacks on Zenoh's receive thread (``indirect=False``), QoS off,
    batching off, shared memory off. Nor, on a later stop, Zenoh channels instead of callbacks
    (replies in a ring channel the caller polls, so the receive thread takes no GIL; model-server
    handlers on threads blocked in a FIFO channel's ``recv``, no executor hand-off): timestamps in
    both processes put the saving at 0.05-0.09 ms of a policy call, but eight alternations of a
    policy server's per-call overhead (caller's latency minus that call's handler time, p50: 0.36-0.74
    ms before, 0.39-0.62 after, new lower in 4 of 8) and two of ``bench/bus.py`` (stream p50
    0.215-0.231 ms before, 0.233-0.234 after) showed none. A full FIFO channel also blocks the
    receive thread, stalling every key from that peer. Of a 0.33-0.38 ms call on a quiet machine,
    the codec and handler are ~0.07 ms in-process (bench/bus.py's codec table; more with cold caches on a loaded machine) and
    the rest is the two Zenoh transits and the thread wake-ups on both sides.
    Calls on one client are serialised (a lock); use one client per thread for concurrency.
    """

    def __init__(self, session: zenoh.Session, key: str, reply_type: type[R], service: str, timeout: float):
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.key, self.reply_type, self.service, self.timeout = key, reply_type, service, timeout
        self._client_id = os.urandom(CLIENT_ID_BYTES)
        self._counter = itertools.count()
        self._lock = threading.Lock()
        self._inbox = _Inbox()
        self._replies = session.declare_subscriber(reply_key(key, self._client_id), self._inbox.handler())
        self._publisher = session.declare_publisher(
            request_key(key), express=True, congestion_control=zenoh.CongestionControl.BLOCK)

    def call(self, request: Message) -> R:
        with self._lock:
            if not self.available:
                raise ServiceUnavailable(self.key, self.service)
            correlation = next(self._counter).to_bytes(8, "little")
            deadline = time.monotonic() + self.timeout
            self._publisher.put(encode(request), attachment=self._client_id + correlation)
            while True:
                reply = self._inbox.get(deadline)  # None at least every LIVENESS_POLL_S
                if reply is None:
                    # A server that dies mid-request never replies: notice it, do not wait out the timeout.
                    if not self.available:
                        raise ServiceUnavailable(self.key, self.service, "the server went away")
                    if time.monotonic() >= deadline:
                        raise RequestTimeout(self.key, self.service, self.timeout)
                    continue
                if reply.attachment is not None and reply.attachment.to_bytes() == correlation:
                    return _raise_if_error(decode(reply.payload.to_bytes(), self.reply_type), self.service)
                # otherwise the late reply of an earlier call that timed out: wait on

    @property
    def available(self) -> bool:
        return self._publisher.matching_status.matching

    def close(self) -> None:
        self._replies.undeclare()
        self._publisher.undeclare()


TRANSPORTS: dict[str, type[Client]] = {"query": QueryClient, "stream": StreamClient}
