"""The bus between real processes on loopback: unique run id, multicast off, explicit endpoints."""

import os
import signal
import threading
import time

import numpy as np
import pytest

from shared.bus import Bus, BusConfig
from shared.errors import BusError, RemoteError, RequestTimeout, ServiceUnavailable, StreamOverflow
from shared.messages import (
    ActionChunk,
    CheckpointAnnouncement,
    Command,
    Observation,
    PolicyRequest,
    Reply,
)

PEER = "tests/shared/bus/peer.py"


def request(instruction="go", noise=None):
    obs = Observation(robot_id="r0", step=0, time=0.0, cameras={"front": np.zeros((96, 96, 3), np.uint8)},
                      state={"proprio": np.zeros(20, np.float32)})
    return PolicyRequest(observation=obs, instruction=instruction, noise=noise)


@pytest.fixture
def peer(processes, run_id, port):
    proc = processes.start(PEER, "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}")
    processes.wait_for_line(proc, "ready")
    return proc


@pytest.fixture
def bus(peer, run_id, port):
    with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",)), run_id) as b:
        yield b


def policy_client(bus, timeout=2.0, transport="query"):
    client = bus.client(bus.keys.policy("stack3"), ActionChunk, "policy", timeout=timeout, transport=transport)
    assert client.wait_available(5.0)
    return client


TRANSPORTS = pytest.mark.parametrize("transport", ["query", "stream"])


@TRANSPORTS
def test_request_reply_round_trip(bus, transport):
    noise = np.random.default_rng(0).standard_normal((16, 7)).astype(np.float32)
    chunk = policy_client(bus, transport=transport).call(request(noise=noise))
    np.testing.assert_array_equal(chunk.actions, noise)
    assert chunk.checkpoint == "c1"


@TRANSPORTS
def test_handler_errors_come_back_typed_and_server_keeps_serving(bus, transport):
    client = policy_client(bus, transport=transport)
    with pytest.raises(RemoteError, match="RuntimeError: kaboom") as err:
        client.call(request("boom"))
    assert err.value.kind == "RuntimeError"
    wrong = bus.client(bus.keys.policy("stack3"), ActionChunk, "policy", timeout=2.0, transport=transport)
    with pytest.raises(RemoteError, match="expected a policy_request") as err:
        wrong.call(Command(name="not a policy request"))
    assert err.value.kind == "WireError" and err.value.field == "type"
    assert client.call(request()).actions.shape == (16, 7)


@TRANSPORTS
def test_missing_server_is_reported_fast_naming_key_and_service(bus, transport):
    client = bus.client(bus.keys.value("stack3"), ActionChunk, "value", timeout=5.0, transport=transport)
    started = time.monotonic()
    with pytest.raises(ServiceUnavailable, match=r"no value service answered at 'skillshot/.*/srv/value/stack3/score'"):
        client.call(request())
    assert time.monotonic() - started < 1.0


@TRANSPORTS
def test_slow_server_times_out_with_a_clear_error(bus, transport):
    client = policy_client(bus, timeout=0.5, transport=transport)
    started = time.monotonic()
    with pytest.raises(RequestTimeout, match="gave no reply within 0.5 s"):
        client.call(request("sleep:2"))
    assert time.monotonic() - started < 1.5


@TRANSPORTS
def test_the_late_reply_of_a_timed_out_call_is_not_taken_for_the_next_ones(bus, transport):
    client = policy_client(bus, timeout=0.3, transport=transport)
    late, fresh = (np.full((16, 7), v, np.float32) for v in (1.0, 2.0))
    with pytest.raises(RequestTimeout):
        client.call(request("sleep:0.6", noise=late))
    time.sleep(0.5)  # the late reply has arrived by now
    np.testing.assert_array_equal(client.call(request(noise=fresh)).actions, fresh)


def test_ctrl_c_interrupts_a_long_query_at_once(bus):
    """A long call (a training phase) from the main thread: SIGINT is not held up until the reply."""
    client = policy_client(bus, timeout=60.0)
    assert client.call(request()).checkpoint == "c1"  # a long-timeout client still returns replies
    with pytest.raises(ServiceUnavailable):  # ...and raises the call's own errors
        bus.client(bus.keys.value("stack3"), ActionChunk, "value", timeout=60.0).call(request())
    sent_after = []

    def interrupt():
        sent_after.append(time.monotonic() - started)
        os.kill(os.getpid(), signal.SIGINT)

    # A shell without job control starts background jobs with SIGINT ignored, and Python keeps an inherited
    # SIG_IGN: install Python's own Ctrl-C handler so the test does not depend on how pytest was launched.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.3, interrupt)
    started = time.monotonic()
    timer.start()
    try:
        client.call(request("sleep:5"))
    except KeyboardInterrupt:
        pass
    else:
        pytest.fail(f"the call returned after {time.monotonic() - started:.2f} s; SIGINT sent after {sent_after} s")
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert time.monotonic() - started < 1.5


@TRANSPORTS
def test_kill_9_of_server_fails_next_request_within_one_second(bus, peer, transport):
    client = policy_client(bus, timeout=5.0, transport=transport)
    client.call(request())
    started = time.monotonic()
    os.kill(peer.pid, signal.SIGKILL)
    peer.wait()
    with pytest.raises(ServiceUnavailable):
        client.call(request())
    assert time.monotonic() - started < 1.0


@TRANSPORTS
def test_kill_9_of_server_with_the_request_in_flight_fails_it_within_one_second(bus, peer, transport):
    """The server dies holding the request: the caller is told, not left to its 5 s timeout."""
    client = policy_client(bus, timeout=5.0, transport=transport)
    threading.Timer(0.2, os.kill, (peer.pid, signal.SIGKILL)).start()
    started = time.monotonic()
    with pytest.raises(ServiceUnavailable, match="went away|answered"):
        client.call(request("sleep:5"))
    assert time.monotonic() - started < 1.2


def test_lossless_stream_delivers_every_message_in_order(bus):
    sub = bus.subscribe(bus.keys.obs("r0"), Observation, mode="queue", capacity=1000)
    time.sleep(0.3)
    control = bus.client(bus.keys.service_op("peer", "0", "publish"), Reply, "peer", timeout=5.0)
    assert control.call(Command(name="publish", args={"n": 200})).data["sent"] == 200
    steps = [sub.recv(timeout=5.0).step for _ in range(200)]
    assert steps == list(range(200))


def test_lossless_stream_skips_a_garbage_sample_and_delivers_the_rest(bus):
    sub = bus.subscribe(bus.keys.obs("r0"), Observation, mode="queue")
    time.sleep(0.3)
    control = bus.client(bus.keys.service_op("peer", "0", "publish"), Reply, "peer", timeout=5.0)
    control.call(Command(name="publish", args={"n": 3, "garbage": True}))
    assert [sub.recv(timeout=5.0).step for _ in range(3)] == [0, 1, 2]  # queued undecoded, decoded when taken
    assert sub.malformed == 1
    assert sub.poll() is None


def test_lossless_stream_overflow_is_an_error_not_silent_loss(bus):
    sub = bus.subscribe(bus.keys.obs("r0"), Observation, mode="queue", capacity=5)
    time.sleep(0.3)
    control = bus.client(bus.keys.service_op("peer", "0", "publish"), Reply, "peer", timeout=5.0)
    control.call(Command(name="publish", args={"n": 50}))
    time.sleep(0.3)
    with pytest.raises(StreamOverflow, match="overflowed its queue of 5"):
        for _ in range(50):
            sub.recv(timeout=1.0)


def test_latest_only_stream_keeps_the_newest_and_drops_garbage(bus):
    sub = bus.subscribe(bus.keys.obs("cam"), Observation, mode="latest")
    time.sleep(0.3)
    control = bus.client(bus.keys.service_op("peer", "0", "publish"), Reply, "peer", timeout=5.0)
    control.call(Command(name="publish", args={"n": 0, "stream": "cam", "garbage": True}))
    with pytest.raises(TimeoutError):
        sub.recv(timeout=0.5)  # the garbage sample is taken, counted, and never delivered
    assert sub.malformed == 1
    # The camera stream is best-effort (it drops under congestion), so on a loaded machine any
    # one burst may lose its last frame: up to three bursts, each must end with its newest.
    for _ in range(3):
        control.call(Command(name="publish", args={"n": 30, "stream": "cam"}))
        time.sleep(0.3)  # the whole burst has arrived: the ring of one holds the newest only
        taken = [sub.recv(timeout=2.0).step]
        while (message := sub.poll()) is not None:
            taken.append(message.step)
        if taken[-1] == 29:
            break
    # one frame, or two if the burst was still arriving when the first was taken; never a backlog
    assert taken[-1] == 29 and len(taken) <= 2, f"a latest-only stream delivered {taken}"
    assert sub.poll() is None


def test_latest_only_camera_frames_come_through_shared_memory(bus):
    sub = bus.subscribe(bus.keys.obs("cam"), Observation, mode="latest")
    time.sleep(0.3)
    control = bus.client(bus.keys.service_op("peer", "0", "publish"), Reply, "peer", timeout=5.0)
    deadline = time.monotonic() + 5.0
    while sub.shared_memory == 0 and time.monotonic() < deadline:
        # Zenoh sets up its shared-memory pool lazily: a session's first frames may go over TCP.
        control.call(Command(name="publish", args={"n": 5, "stream": "cam", "camera": True}))
        try:
            frame = sub.recv(timeout=2.0)
        except TimeoutError:  # best-effort: a loaded machine may drop a whole burst
            continue
        assert frame.cameras["front"].shape == (96, 96, 3)
    assert sub.shared_memory >= 1  # same host: the 27 kB frames travel through shared memory


def test_a_closed_latest_subscription_says_so():
    with Bus(BusConfig(), "closed-sub") as bus:
        sub = bus.subscribe(bus.keys.obs("cam"), Observation, mode="latest")
        sub.close()
        with pytest.raises(BusError, match="closed"):
            sub.recv()


def test_closing_a_queue_subscription_wakes_its_waiting_consumer(bus):
    sub = bus.subscribe(bus.keys.obs("r0"), Observation, mode="queue")
    time.sleep(0.3)
    control = bus.client(bus.keys.service_op("peer", "0", "publish"), Reply, "peer", timeout=5.0)
    control.call(Command(name="publish", args={"n": 5}))
    assert sub.recv(timeout=5.0).step == 0
    errors: list[Exception] = []

    def consume() -> None:
        try:
            while True:
                sub.recv()  # no timeout: only the close can end this wait
        except BusError as exc:
            errors.append(exc)

    waiting = threading.Thread(target=consume, daemon=True)
    waiting.start()
    time.sleep(0.2)  # it has taken the other four and waits
    sub.close()
    waiting.join(timeout=2.0)
    assert not waiting.is_alive() and "closed" in str(errors[0])
    with pytest.raises(BusError, match="closed"):
        sub.poll()


def test_late_joiner_gets_the_latched_checkpoint(bus):
    time.sleep(0.2)
    seen = []
    bus.follow_latched(bus.keys.checkpoint("policy/stack3"), CheckpointAnnouncement, seen.append)
    assert [c.checkpoint_id for c in seen] == ["c1"]
    control = bus.client(bus.keys.service_op("peer", "0", "announce"), Reply, "peer", timeout=5.0)
    control.call(Command(name="announce", args={"id": "c2"}))
    deadline = time.monotonic() + 3.0
    while len(seen) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert [c.checkpoint_id for c in seen] == ["c1", "c2"]
    assert bus.latest_latched(bus.keys.checkpoint("policy/stack3"), CheckpointAnnouncement).checkpoint_id == "c2"


def test_liveliness_discovers_and_detects_death(bus, peer):
    changes = []
    bus.watch_alive(lambda role, inst, alive: changes.append((role, inst, alive)))
    assert ("peer", "0") in bus.alive()
    deadline = time.monotonic() + 3.0
    while ("peer", "0", True) not in changes and time.monotonic() < deadline:
        time.sleep(0.02)
    assert ("peer", "0", True) in changes
    os.kill(peer.pid, signal.SIGKILL)
    deadline = time.monotonic() + 3.0
    while ("peer", "0", False) not in changes and time.monotonic() < deadline:
        time.sleep(0.02)
    assert ("peer", "0", False) in changes
    assert ("peer", "0") not in bus.alive()


def test_through_a_router_in_client_mode(processes, run_id, port):
    router = processes.start("-m", "services.router", "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}")
    processes.wait_for_line(router, "live on run")
    endpoint = f"tcp/127.0.0.1:{port}"
    server = processes.start(PEER, "--run-id", run_id, "--connect", endpoint, "--mode", "client")
    processes.wait_for_line(server, "ready")
    with Bus(BusConfig(mode="client", connect=(endpoint,)), run_id) as b:
        assert policy_client(b).call(request()).actions.shape == (16, 7)
        assert {("router", "0"), ("peer", "0")} <= set(b.alive())


def test_other_runs_are_invisible(peer, port):
    with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",)), "another-run") as b:
        assert b.alive() == []
        with pytest.raises(ServiceUnavailable):
            b.client(b.keys.policy("stack3"), ActionChunk, "policy", timeout=1.0).call(request())
