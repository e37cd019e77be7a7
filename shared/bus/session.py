"""The Bus: one Zenoh session per process, with typed request/reply, pub/sub, latched
topics and liveliness. This package is the only place in skillshot that imports zenoh.

Threading contract: handlers and callbacks run on Zenoh's callback thread (zenoh-python
hands each sample from its receive thread to one Python thread; measured here, running them
on the receive thread itself was no faster). Keep them short (decode, hand off, reply); a
server whose work is long, or must stay on one thread (an OpenGL context, a CUDA stream),
passes an ``executor`` to :meth:`Bus.serve` so the callback thread is never blocked.

Never fork a process after opening a Bus (Zenoh's threads do not survive fork): start
children with ``subprocess`` or the ``spawn`` multiprocessing context.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any, TypeVar

import zenoh

from shared.bus.config import BusConfig
from shared.bus.rpc import TRANSPORTS, Client, serve_rpc
from shared.errors import BusError, StreamOverflow, WireError
from shared.keys import Keys
from shared.messages import Message, decode, encode

log = logging.getLogger("skillshot.bus")

M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)

DEFAULT_TIMEOUT_S = 5.0
LATEST_SPIN_S = 0.0002  # a latest-only recv with a timeout polls yielding the CPU this long,
LATEST_POLL_S = 0.0005  # then sleeps this long between polls
_CLOSED = object()  # queued when a queue-mode subscription closes: wakes a consumer waiting on it


def _zenoh_config(config: BusConfig) -> zenoh.Config:
    zconf = zenoh.Config()
    for path, value in config.to_json5_items().items():
        zconf.insert_json5(path, value)
    return zconf


class Subscription:
    """Messages of one type from one key.

    ``mode="latest"`` keeps only the newest sample (camera streams: a slow consumer sees
    fresh frames, never a backlog). The sample waits, undecoded, in a Zenoh ring channel of
    one: Zenoh's receive thread never takes the GIL for a frame, a frame replaced before it is
    taken is never decoded, and :meth:`recv` decodes only the one it returns.
    ``mode="queue"`` keeps every sample in a bounded queue; if it fills, the next :meth:`recv`
    raises :class:`StreamOverflow` (samples were lost and the consumer must know). Samples
    wait there undecoded too: zenoh-python's callback thread only appends one, and the
    consumer decodes while Zenoh takes the next (1.3x the frames/s of decoding in the
    callback, ``bench/bus.py``; copying each payload out in the callback instead gave back
    most of that). A waiting sample holds Zenoh's buffer: a backlog of large payloads holds
    the publisher's shared-memory pool (16 MiB, ~600 camera frames), and the publisher
    sends further frames to every subscriber by copy until it drains, so keep ``capacity``
    near the backlog a consumer may really build.
    Malformed samples are logged and counted when taken, never delivered.
    """

    def __init__(self, key: str, message_type: type[M], mode: str, capacity: int):
        if mode not in ("latest", "queue"):
            raise ValueError(f"subscription mode {mode!r} must be 'latest' or 'queue'")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.key, self.message_type, self.mode, self.capacity = key, message_type, mode, capacity
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._overflowed = False
        self.malformed = 0
        self.shared_memory = 0  # latest mode: samples taken that arrived through Zenoh shared memory
        self._subscriber: Any = None

    def _declare(self, session: zenoh.Session) -> None:
        handler = zenoh.handlers.RingChannel(1) if self.mode == "latest" else self._on_sample
        self._subscriber = session.declare_subscriber(self.key, handler)

    def _decode(self, sample: zenoh.Sample) -> M | None:
        try:
            return decode(sample.payload.to_bytes(), self.message_type)
        except WireError as exc:
            self.malformed += 1
            log.warning("dropping malformed sample on %s: %s", sample.key_expr, exc)
            return None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """Queue mode, on zenoh-python's callback thread: append, never block (only this thread
        appends, so the size it reads cannot grow before the append)."""
        if self._queue.qsize() >= self.capacity:
            self._overflowed = True
        else:
            self._queue.put(sample)

    def _take(self) -> M | None:
        """Latest mode: decode the waiting sample, if any."""
        while True:
            sample = self._ring().try_recv()
            if sample is None:
                return None
            message = self._decode_taken(sample)
            if message is not None:
                return message

    def _decode_taken(self, sample: zenoh.Sample) -> M | None:
        if sample.payload.as_shm() is not None:
            self.shared_memory += 1
        return self._decode(sample)

    def _ring(self) -> Any:
        if self._subscriber is None:
            raise BusError(f"the subscription to {self.key!r} is closed")
        return self._subscriber

    def recv(self, timeout: float | None = None) -> M:
        """The next message; raises TimeoutError after ``timeout`` s, StreamOverflow on loss."""
        if self.mode == "queue":
            deadline = None if timeout is None else time.monotonic() + timeout
            while True:
                remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
                try:
                    message = self._decode(self._queued(remaining))
                except queue.Empty:
                    raise TimeoutError(f"no message on {self.key!r} within {timeout} s") from None
                if message is not None:
                    return message
        message = self._take()
        if message is not None:
            return message
        if timeout is None:  # block in Zenoh's channel (GIL released) until a sample or close
            while message is None:
                try:
                    sample = self._ring().recv()
                except zenoh.ZError:
                    raise BusError(f"the subscription to {self.key!r} was closed") from None
                message = self._decode_taken(sample)
            return message
        # Zenoh's channel has no timed wait: poll it, yielding the CPU at first (a stream's next
        # frame is usually that close), then sleeping between polls.
        started = time.monotonic()
        deadline = started + timeout
        while True:
            message = self._take()
            if message is not None:
                return message
            now = time.monotonic()
            if now >= deadline:
                raise TimeoutError(f"no message on {self.key!r} within {timeout} s")
            if now - started < LATEST_SPIN_S:
                os.sched_yield()
            else:
                time.sleep(min(LATEST_POLL_S, deadline - now))

    def poll(self) -> M | None:
        """The next message if one is waiting, else None."""
        if self.mode == "latest":
            return self._take()
        while True:
            try:
                message = self._decode(self._queued(0.0))
            except queue.Empty:
                return None
            if message is not None:
                return message

    def _queued(self, timeout: float | None) -> zenoh.Sample:
        """Queue mode: the next waiting sample, within ``timeout`` s (None: however long); raises
        queue.Empty, StreamOverflow, or BusError once closed."""
        if self._overflowed:
            raise StreamOverflow(self.key, self.capacity)
        sample = self._queue.get(timeout=timeout)
        if sample is _CLOSED:
            self._queue.put(_CLOSED)  # for any other thread waiting on this subscription
            raise BusError(f"the subscription to {self.key!r} was closed")
        return sample

    def close(self) -> None:
        """Stop receiving; what was queued is dropped (with the buffers it held), and a consumer
        waiting in :meth:`recv` gets a BusError."""
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
            if self.mode == "queue":
                while True:
                    try:
                        self._queue.get_nowait()
                    except queue.Empty:
                        break
                self._queue.put(_CLOSED)


class Publisher:
    """Typed publisher. ``lossless`` blocks on congestion instead of dropping (events, actions);
    the default drops under congestion, which is right for camera frames."""

    def __init__(self, session: zenoh.Session, key: str, lossless: bool, express: bool):
        self.key = key
        self._publisher = session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK if lossless else zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.RELIABLE if lossless else zenoh.Reliability.BEST_EFFORT,
            express=express,
        )

    def put(self, message: Message) -> None:
        self._publisher.put(encode(message))

    def close(self) -> None:
        self._publisher.undeclare()


class LatchedPublisher(Publisher):
    """A publisher whose last message is also served to late joiners (checkpoints)."""

    def __init__(self, session: zenoh.Session, key: str):
        super().__init__(session, key, lossless=True, express=False)
        self._last: bytes | None = None
        self._lock = threading.Lock()
        self._queryable = session.declare_queryable(key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        with query:
            with self._lock:
                last = self._last
            if last is not None:
                query.reply(self.key, last)

    def put(self, message: Message) -> None:
        payload = encode(message)
        with self._lock:
            self._last = payload
        self._publisher.put(payload)

    def close(self) -> None:
        self._queryable.undeclare()
        super().close()


class Bus:
    """A process's connection to skillshot's bus, scoped to one run's keys."""

    def __init__(self, config: BusConfig, run_id: str):
        self.config = config
        self.keys = Keys(run_id)
        self._session = zenoh.open(_zenoh_config(config))
        self._closables: list[Any] = []
        self._closed = False

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def zid(self) -> str:
        return str(self._session.zid())

    def connected_peers(self) -> dict[str, list[str]]:
        """Zenoh ids of the routers and peers this session is connected to."""
        info = self._session.info
        return {"routers": [str(z) for z in info.routers_zid()], "peers": [str(z) for z in info.peers_zid()]}

    # --- request / reply -----------------------------------------------------------------

    def serve(
        self,
        key: str,
        handler: Callable[[M], Message],
        request_type: type[M],
        service: str,
        executor: Executor | None = None,
    ) -> None:
        """Answer requests at ``key`` with ``handler(request) -> reply`` (both transports).

        A request that fails to decode, or a handler that raises, gets an :class:`ErrorReply`
        naming the problem; the server keeps serving. Without ``executor`` the handler runs on
        Zenoh's callback thread (lowest latency, for sub-millisecond handlers); with one, each
        request is handed to it (long handlers; handlers bound to one thread). The caller
        owns the executor and shuts it down.
        """
        self._closables.extend(serve_rpc(self._session, key, handler, request_type, service, executor))

    def client(self, key: str, reply_type: type[R], service: str, timeout: float = DEFAULT_TIMEOUT_S,
               transport: str = "query") -> Client:
        """A typed client for ``key``; ``transport`` is "query" (default) or "stream" (see shared.bus.rpc)."""
        if transport not in TRANSPORTS:
            raise ValueError(f"transport {transport!r} must be one of {sorted(TRANSPORTS)}")
        client = TRANSPORTS[transport](self._session, key, reply_type, service, timeout)
        self._closables.append(client)
        return client

    # --- pub / sub -----------------------------------------------------------------------

    def publisher(self, key: str, lossless: bool = False, express: bool = True) -> Publisher:
        publisher = Publisher(self._session, key, lossless=lossless, express=express)
        self._closables.append(publisher)
        return publisher

    def latched_publisher(self, key: str) -> LatchedPublisher:
        publisher = LatchedPublisher(self._session, key)
        self._closables.append(publisher)
        return publisher

    def subscribe(self, key: str, message_type: type[M], mode: str = "latest", capacity: int = 1024) -> Subscription:
        subscription = Subscription(key, message_type, mode, capacity)
        subscription._declare(self._session)
        self._closables.append(subscription)
        return subscription

    def on_message(self, key: str, message_type: type[M], callback: Callable[[M], None]) -> None:
        """Call ``callback(message)`` on Zenoh's thread for every valid message at ``key``."""
        def deliver(sample: zenoh.Sample) -> None:
            try:
                message = decode(sample.payload.to_bytes(), message_type)
            except WireError as exc:
                log.warning("dropping malformed sample on %s: %s", sample.key_expr, exc)
                return
            try:
                callback(message)
            except Exception:
                log.exception("callback for %s failed", key)

        self._closables.append(self._session.declare_subscriber(key, deliver))

    def latest_latched(self, key: str, message_type: type[M], timeout: float = 1.0) -> M | None:
        """The last message a :class:`LatchedPublisher` put at ``key``, or None if none yet."""
        for reply in self._session.get(key, timeout=timeout):
            if reply.ok is not None:
                try:
                    return decode(reply.ok.payload.to_bytes(), message_type)
                except WireError as exc:
                    log.warning("ignoring malformed latched value at %s: %s", key, exc)
        return None

    def follow_latched(self, key: str, message_type: type[M], callback: Callable[[M], None],
                       timeout: float = 1.0) -> None:
        """Deliver the current latched value (if any) and every later one to ``callback``."""
        self.on_message(key, message_type, callback)
        current = self.latest_latched(key, message_type, timeout)
        if current is not None:
            callback(current)

    # --- liveliness ----------------------------------------------------------------------

    def declare_alive(self, role: str, instance: str) -> None:
        """Announce this process as ``role/instance`` until the session closes or dies."""
        self._closables.append(self._session.liveliness().declare_token(self.keys.alive(role, instance)))

    def alive(self, timeout: float = 1.0) -> list[tuple[str, str]]:
        """Live ``(role, instance)`` pairs of this run."""
        found = []
        for reply in self._session.liveliness().get(self.keys.all_alive(), timeout=timeout):
            if reply.ok is not None:
                parsed = self.keys.parse_alive(str(reply.ok.key_expr))
                if parsed:
                    found.append(parsed)
        return sorted(set(found))

    def watch_alive(self, callback: Callable[[str, str, bool], None]) -> None:
        """``callback(role, instance, alive)`` for every service that appears or dies (history included)."""
        def deliver(sample: zenoh.Sample) -> None:
            parsed = self.keys.parse_alive(str(sample.key_expr))
            if parsed:
                callback(parsed[0], parsed[1], sample.kind == zenoh.SampleKind.PUT)

        self._closables.append(
            self._session.liveliness().declare_subscriber(self.keys.all_alive(), deliver, history=True)
        )

    # --- lifecycle -----------------------------------------------------------------------

    def close(self) -> None:
        """Undeclare everything and close the session; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        for closable in reversed(self._closables):
            try:
                closable.undeclare() if hasattr(closable, "undeclare") else closable.close()
            except Exception:  # a peer may already be gone; closing must still finish
                log.debug("error while closing %r", closable, exc_info=True)
        self._session.close()
