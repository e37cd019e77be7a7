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
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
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
LIVENESS_POLL_S = 0.05  # while waiting for a stream reply, how often to check the server is still there
RECENT_CALLS = 8  # a caller's doze is planned from its fastest of this many recent replies
DOZE_MARGIN_S = 0.00025  # it wakes this long before that reply would be due (a sleep overshoots ~0.1 ms)
MIN_DOZE_S = 0.0002  # a shorter doze is not worth a sleep: spin from the start
DOZE_STEP_S = 0.01  # the longest single sleep of a doze (a train request dozes for minutes)
SPIN_S = 0.002  # a caller that does not doze (fast round trips) polls yielding the CPU this long
DOZED_SPIN_S = 0.0005  # after a doze it yields this long; then both sleep POLL_S between polls
POLL_S = 0.0002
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


class _ReplyWait:
    """How a caller polls its reply channel without burning the core its server needs.

    It dozes (sleeps, in steps of at most ``DOZE_STEP_S``) until shortly before its fastest recent reply
    was due, then yields the CPU in a tight poll for ``DOZED_SPIN_S``, then sleeps ``POLL_S`` between
    polls; a caller of round trips too short to doze on spins for ``SPIN_S`` first, as before.
    A model server and its caller share this machine's 2 cores, and a core busy in a spin loop slows a
    torch forward on the other one by 40 % or more here, so a caller that spins through a 1.5 ms policy
    call slows the very reply it waits for. Dozing through the part of the call it knows from experience
    frees that core and still wakes in time for a reply as fast as the fastest recent one. Through the
    policy server (``state`` policy, interleaved blocks) p50 was 1.95-2.19 ms against 2.00-2.58 ms with
    the 2 ms spin this replaced, and the caller's CPU per call 0.47-0.55 ms against 0.90-1.30 ms. Both
    clients wait in this Python loop rather than in Zenoh, so a signal handler runs between polls.
    """

    def __init__(self) -> None:
        self._recent: deque[float] = deque(maxlen=RECENT_CALLS)
        self._doze_s, self._spin_until_s = 0.0, SPIN_S

    def pause(self, elapsed: float) -> None:
        if elapsed < self._doze_s:  # in steps, so the caller's liveness and deadline checks keep running
            time.sleep(min(self._doze_s - elapsed, DOZE_STEP_S))
        elif elapsed < self._spin_until_s:
            os.sched_yield()
        else:
            time.sleep(POLL_S)

    def replied(self, elapsed: float) -> None:
        self._recent.append(elapsed)
        doze = min(self._recent) - DOZE_MARGIN_S
        self._doze_s = doze if doze >= MIN_DOZE_S else 0.0
        self._spin_until_s = self._doze_s + DOZED_SPIN_S if self._doze_s else SPIN_S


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
        self._wait = _ReplyWait()

    def call(self, request: Message) -> R:
        payload = encode(request)
        started = time.monotonic()
        replies = self._querier.get(payload=payload)
        while True:
            try:
                reply = replies.try_recv()
            except zenoh.ZError:  # the query is finalised (Zenoh's own timeout bounds it) with no reply
                break
            if reply is None:
                self._wait.pause(time.monotonic() - started)
                continue
            self._wait.replied(time.monotonic() - started)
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

    Replies land in a Zenoh FIFO channel (no Python callback on Zenoh's receive thread) that the
    caller polls (:class:`_ReplyWait`).
    Measured on this 2-core machine: p50 0.42-0.59 ms vs 0.70-0.85 ms with a callback + queue.
    No better in interleaved A/B runs (same p50 within noise, 0.37-0.47 ms): a blocking ``recv``
    on the channel, server callbacks on Zenoh's receive thread (``indirect=False``), QoS off,
    batching off, shared memory off. Of a 0.33-0.38 ms call on a quiet machine, the codec and handler
    are ~0.07 ms in-process (bench/bus.py's codec table; more with cold caches on a loaded machine) and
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
        self._wait = _ReplyWait()
        self._replies = session.declare_subscriber(reply_key(key, self._client_id))
        self._publisher = session.declare_publisher(
            request_key(key), express=True, congestion_control=zenoh.CongestionControl.BLOCK)

    def call(self, request: Message) -> R:
        with self._lock:
            if not self._publisher.matching_status.matching:
                raise ServiceUnavailable(self.key, self.service)
            correlation = next(self._counter).to_bytes(8, "little")
            started = time.monotonic()
            deadline, next_check = started + self.timeout, started + LIVENESS_POLL_S
            self._publisher.put(encode(request), attachment=self._client_id + correlation)
            while True:
                reply = self._replies.try_recv()
                if reply is not None:
                    if reply.attachment is not None and reply.attachment.to_bytes() == correlation:
                        self._wait.replied(time.monotonic() - started)
                        return _raise_if_error(decode(reply.payload.to_bytes(), self.reply_type), self.service)
                    continue  # the late reply of an earlier call that timed out
                now = time.monotonic()
                if now >= next_check:
                    # A server that dies mid-request never replies: notice it, do not wait out the timeout.
                    if not self._publisher.matching_status.matching:
                        raise ServiceUnavailable(self.key, self.service, "the server went away")
                    next_check = now + LIVENESS_POLL_S
                if now >= deadline:
                    raise RequestTimeout(self.key, self.service, self.timeout)
                self._wait.pause(now - started)

    @property
    def available(self) -> bool:
        return self._publisher.matching_status.matching

    def close(self) -> None:
        self._replies.undeclare()
        self._publisher.undeclare()


TRANSPORTS: dict[str, type[Client]] = {"query": QueryClient, "stream": StreamClient}
