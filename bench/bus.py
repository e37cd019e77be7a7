"""Benchmark: the policy call and a camera stream over the bus vs an openpi-style websocket.

Both transports carry the same typed messages through the same codec, so the comparison is
transport only. Latency is measured in interleaved blocks (zenoh, websocket, in-process,
repeat) so machine noise hits all three alike; so is the camera stream, in rounds of one
window each. A stream window times the bus's work on frames rendered beforehand: encode,
send, receive and decode every frame (both transports), as the policy-call loop times the
call on a request built once. The zenoh sender is a lossless publisher for that row (it
blocks, like the websocket, rather than encode frames it would drop); the latest-only row is
how a camera consumer takes frames from a dropping publisher.

    python bench/bus.py [--blocks 10] [--calls 300] [--rounds 15] [--stream-seconds 0.5]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import select
import subprocess
import sys
import threading
import time
import timeit

import numpy as np

from shared.bus import Bus, BusConfig
from shared.errors import StreamOverflow
from shared.messages import (
    ActionChunk,
    Command,
    Observation,
    PolicyRequest,
    Reply,
    decode,
    encode,
)
from shared.ports import free_port

RUN_ID = "bench-bus"
REPLY_ACTIONS = np.zeros((16, 7), np.float32)
FRAME_POOL = 256  # distinct camera frames a stream cycles through
END_STEP = 10**6  # the step of the frame that closes a zenoh stream window
START_TIMEOUT_S = 60.0  # a server child that is not serving by then has failed
STREAM_QUEUE = 8192  # the every-frame subscription's queue: a window's backlog must fit in it


def make_request() -> PolicyRequest:
    rng = np.random.default_rng(0)
    cams = {name: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8) for name in ("front", "wrist")}
    obs = Observation(robot_id="r0", step=0, time=0.0, cameras=cams,
                      state={"proprio": rng.standard_normal(20).astype(np.float32)})
    return PolicyRequest(observation=obs, instruction="stack the cubes")


def make_frame(step: int) -> Observation:
    return Observation(robot_id="cam", step=step, time=step * 0.1,
                       cameras={"front": np.full((96, 96, 3), step % 255, np.uint8)})


def rendered_frames() -> list[Observation]:
    """The camera's frames, rendered before any window: a stream window times the bus's work
    (encode, send, receive, decode), not the camera's, as the policy-call loop does."""
    return [make_frame(step) for step in range(FRAME_POOL)]


def policy_handler(request: PolicyRequest) -> ActionChunk:
    return ActionChunk(actions=REPLY_ACTIONS, source="policy", checkpoint="bench")


# --- servers (run in a child process) -------------------------------------------------------

def serve_zenoh(port: int) -> None:
    bus = Bus(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)), RUN_ID)
    bus.serve(bus.keys.policy("bench"), policy_handler, PolicyRequest, "policy")
    # The camera stream drops frames under congestion (a sim's observations); the lossless one
    # blocks instead (a sim's recorded frames: the recorder must get every one).
    publishers = {"drop": bus.publisher(bus.keys.obs("cam"), lossless=False, express=False),
                  "lossless": bus.publisher(bus.keys.obs("cam-lossless"), lossless=True, express=False)}
    rendered = rendered_frames()
    end = make_frame(END_STEP)
    last_run = {"sent": 0, "seconds": 0.0}

    def stream(command: Command) -> Reply:
        frames = publishers[command.args.get("publisher", "drop")]

        def run() -> None:
            started = time.monotonic()
            deadline = started + float(command.args["seconds"])
            sent = 0
            while time.monotonic() < deadline:
                frames.put(rendered[sent % FRAME_POOL])
                sent += 1
            last_run.update(sent=sent, seconds=time.monotonic() - started)
            for _ in range(3):  # best effort: repeat the closing frame
                time.sleep(0.01)
                frames.put(end)
        threading.Thread(target=run, daemon=True).start()
        return Reply(data={})

    bus.serve(bus.keys.service_op("bench", "0", "stream"), stream, Command, "bench")
    bus.serve(bus.keys.service_op("bench", "0", "sent"), lambda _c: Reply(data=dict(last_run)), Command, "bench")
    print("ready", flush=True)
    threading.Event().wait()


def run_websocket_server(handle, port: int) -> None:
    """Serve ``handle`` (an asyncio websocket handler) on loopback ``port`` until killed, as openpi's
    server does: no compression, no size limit; prints "ready" once listening."""
    import websockets.asyncio.server as ws_server

    async def main() -> None:
        async with ws_server.serve(handle, "127.0.0.1", port, compression=None, max_size=None):
            print("ready", flush=True)
            await asyncio.Future()

    asyncio.run(main())


def serve_websocket(port: int) -> None:
    rendered = rendered_frames()

    async def handle(ws) -> None:
        async for data in ws:
            message = decode(data)
            if isinstance(message, Command):
                deadline = time.monotonic() + float(message.args["seconds"])
                sent = 0
                while time.monotonic() < deadline:
                    await ws.send(encode(rendered[sent % FRAME_POOL]))
                    sent += 1
                await ws.send(encode(Reply(data={"done": True})))
            else:
                await ws.send(encode(policy_handler(message)))

    run_websocket_server(handle, port)


# --- clients --------------------------------------------------------------------------------

def percentiles(samples: list[float]) -> tuple[float, float]:
    arr = np.asarray(samples) * 1e3
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def timed_calls(call, n: int, gap_s: float = 0.0) -> list[float]:
    """Seconds each of ``n`` calls took (``gap_s``: idle time before each, not timed)."""
    out = []
    for _ in range(n):
        if gap_s:
            time.sleep(gap_s)
        t0 = time.perf_counter()
        call()
        out.append(time.perf_counter() - t0)
    return out


def start_ready(argv: list[str], what: str) -> subprocess.Popen:
    """A bench server child (``python argv...``), once it has printed "ready" (within ``START_TIMEOUT_S``)."""
    proc = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], START_TIMEOUT_S)
    if not ready or "ready" not in proc.stdout.readline():
        proc.kill()
        proc.wait()
        raise RuntimeError(f"the {what} did not start within {START_TIMEOUT_S:g} s")
    return proc


def start_server(kind: str, port: int) -> subprocess.Popen:
    return start_ready([__file__, "--serve", kind, "--port", str(port)], f"{kind} server")


def zenoh_latest_window(bus: Bus, seconds: float) -> tuple[float, float, float]:
    """One window of the camera stream taken latest-only, as a camera consumer takes it:
    (frames/s decoded, frames/s published, share of the frames taken that came through shared memory).

    The consumer decodes each frame it takes; the frames Zenoh's ring replaced before it came
    back are never decoded. Its subscription lives for the window only, so it costs the other
    windows nothing."""
    sub = bus.subscribe(bus.keys.obs("cam"), Observation, mode="latest")
    try:
        time.sleep(0.3)
        bus.client(bus.keys.service_op("bench", "0", "stream"), Reply, "bench").call(
            Command(name="stream", args={"seconds": seconds}))
        sub.recv(timeout=2.0)
        t_first = t_last = time.perf_counter()
        count = 1
        while sub.recv(timeout=2.0).step != END_STEP:
            t_last = time.perf_counter()
            count += 1
    finally:
        sub.close()
    run = bus.client(bus.keys.service_op("bench", "0", "sent"), Reply, "bench").call(Command(name="sent")).data
    return (count - 1) / max(t_last - t_first, 1e-9), run["sent"] / max(run["seconds"], 1e-9), sub.shared_memory / (count + 1)


def cpu_seconds(*pids: int) -> float:
    """User + system CPU time the processes (all their threads) have used so far (Linux)."""
    total = 0
    for pid in pids:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])
    return total / os.sysconf("SC_CLK_TCK")


def zenoh_every_frame_window(bus: Bus, server_pid: int, seconds: float) -> tuple[float, float]:
    """One window with a queue subscription whose consumer decodes every frame (a consumer that
    must see each one): (frames/s, CPU seconds per frame of sender and receiver processes
    together). NaN frames/s if the queue overflowed (the consumer fell behind: frames lost).
    The subscription lives for the window only, as the latest-only window's."""
    stamps: list[float] = []
    sub = bus.subscribe(bus.keys.obs("cam-lossless"), Observation, mode="queue", capacity=STREAM_QUEUE)
    try:
        time.sleep(0.3)
        cpu = cpu_seconds(os.getpid(), server_pid)
        bus.client(bus.keys.service_op("bench", "0", "stream"), Reply, "bench").call(
            Command(name="stream", args={"seconds": seconds, "publisher": "lossless"}))
        while sub.recv(timeout=2.0).step != END_STEP:
            stamps.append(time.perf_counter())
        cpu = cpu_seconds(os.getpid(), server_pid) - cpu
    except StreamOverflow:
        return float("nan"), float("nan")
    finally:
        sub.close()
    if len(stamps) < 2:
        return 0.0, float("nan")
    return (len(stamps) - 1) / max(stamps[-1] - stamps[0], 1e-9), cpu / len(stamps)


def websocket_window(ws, server_pid: int, seconds: float) -> tuple[float, float]:
    """One window of the camera stream over the websocket, every frame decoded:
    (frames/s, CPU seconds per frame of sender and receiver processes together)."""
    cpu = cpu_seconds(os.getpid(), server_pid)
    ws.send(encode(Command(name="stream", args={"seconds": seconds})))
    count, first, last = 0, 0.0, 0.0
    while True:
        message = decode(ws.recv())
        if isinstance(message, Reply):
            break
        last = time.perf_counter()
        if count == 0:
            first = last
        count += 1
    cpu = cpu_seconds(os.getpid(), server_pid) - cpu
    return (count - 1) / max(last - first, 1e-9), cpu / max(count, 1)


def stream_rounds(bus: Bus, ws, pids: tuple[int, int], rounds: int,
                  seconds: float) -> tuple[dict[str, list[float]], int]:
    """Interleaved windows (zenoh every frame, websocket, zenoh latest-only), the first two in
    alternating order, so machine noise hits all alike: (measurements per key, rounds dropped
    because the every-frame queue overflowed)."""
    zenoh_latest_window(bus, 0.3)  # warm-up: Zenoh sets up its shared-memory pool lazily
    out: dict[str, list[float]] = {key: [] for key in (
        "latest", "published", "shared_memory", "every", "every_cpu", "websocket", "websocket_cpu")}
    overflowed = 0
    for r in range(rounds):
        pair = [("every", lambda: zenoh_every_frame_window(bus, pids[0], seconds)),
                ("websocket", lambda: websocket_window(ws, pids[1], seconds))]
        measured = {key: window() for key, window in (pair if r % 2 == 0 else pair[::-1])}
        if math.isnan(measured["every"][0]):
            overflowed += 1  # the round is dropped for both transports: the ratio is taken per round
        else:
            for key, (fps, cpu) in measured.items():
                out[key].append(fps)
                out[f"{key}_cpu"].append(cpu)
        taken, published, shared_memory = zenoh_latest_window(bus, seconds)
        out["latest"].append(taken)
        out["published"].append(published)
        out["shared_memory"].append(shared_memory)
        print(f"\rstream round {r + 1}/{rounds}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    if not out["every"]:
        raise SystemExit(f"every one of {rounds} camera rounds overflowed the every-frame consumer's queue of "
                         f"{STREAM_QUEUE}: no frames/s to compare (the machine is too loaded, or use --stream-seconds 0.2)")
    return out, overflowed


def codec_table() -> str:
    """Codec cost per message, best of 30 repeats (the CPU work every transport row above pays, and
    robust to a loaded machine, unlike a round trip)."""
    request, frame = make_request(), make_frame(1)
    reply = policy_handler(request)
    rows = [("policy request (2 x 96x96x3 uint8 + 20 float32)", request, PolicyRequest),
            ("action chunk reply (16x7 float32)", reply, ActionChunk),
            ("camera frame (96x96x3 uint8)", frame, Observation)]
    lines = ["| message | bytes | encode us | decode us |", "|---|---:|---:|---:|"]
    for name, message, cls in rows:
        data = encode(message)
        cost = [min(timeit.repeat(fn, number=200, repeat=30)) / 200 * 1e6
                for fn in (lambda m=message: encode(m), lambda d=data, c=cls: decode(d, c))]
        lines.append(f"| {name} | {len(data):,} | {cost[0]:.1f} | {cost[1]:.1f} |")
    return "\n".join(lines)


def run(blocks: int, calls: int, rounds: int, stream_seconds: float) -> None:
    from websockets.sync.client import connect

    zport, wport = free_port(), free_port()
    servers = [start_server("zenoh", zport), start_server("websocket", wport)]
    try:
        request = make_request()
        config = BusConfig(connect=(f"tcp/127.0.0.1:{zport}",), listen=("tcp/127.0.0.1:0",))
        with Bus(config, RUN_ID) as bus, \
                connect(f"ws://127.0.0.1:{wport}", compression=None, max_size=None) as ws:
            query = bus.client(bus.keys.policy("bench"), ActionChunk, "policy", timeout=5.0)
            stream = bus.client(bus.keys.policy("bench"), ActionChunk, "policy", timeout=5.0, transport="stream")
            query.wait_available(5.0)
            stream.wait_available(5.0)
            variants = {
                "zenoh stream (pub/sub + correlation id, express)": lambda: stream.call(request),
                "zenoh query (querier / queryable)": lambda: query.call(request),
                "websocket + msgpack (openpi-style)": lambda: (ws.send(encode(request)), decode(ws.recv())),
                "in-process (encode/decode, no transport)": lambda: decode(
                    encode(policy_handler(decode(encode(request), PolicyRequest)))),
            }
            samples: dict[str, list[float]] = {name: [] for name in variants}
            for call in variants.values():
                timed_calls(call, 100)  # warm-up
            for block in range(blocks):
                for name, call in variants.items():
                    samples[name] += timed_calls(call, calls)
                print(f"\rlatency block {block + 1}/{blocks}", end="", file=sys.stderr, flush=True)
            print(file=sys.stderr)
            stream, overflowed = stream_rounds(bus, ws, (servers[0].pid, servers[1].pid), rounds, stream_seconds)
    finally:
        for proc in servers:
            proc.kill()
            proc.wait()

    payload = len(encode(request))
    ws_p50, ws_p99 = percentiles(samples["websocket + msgpack (openpi-style)"])
    print(f"\n## Policy call: {payload / 1000:.1f} kB request -> 16x7 float32 reply, "
          f"{blocks} interleaved blocks x {calls} calls\n")
    print("| transport | p50 ms | p99 ms | p50 / websocket |")
    print("|---|---:|---:|---:|")
    for name, lat in samples.items():
        p50, p99 = percentiles(lat)
        print(f"| {name} | {p50:.3f} | {p99:.3f} | {p50 / ws_p50:.2f} |")
    print("\n## Codec: one message through the shared codec, no transport (best of 30 repeats)\n")
    print(codec_table())
    z50, z99 = percentiles(samples["zenoh stream (pub/sub + correlation id, express)"])
    ratios = [z / w for z, w in zip(stream["every"], stream["websocket"], strict=True)]
    ratio = float(np.median(ratios))
    print(f"\n## Camera stream: 96x96x3 uint8 Observation messages, sender -> receiver process, "
          f"{rounds} interleaved rounds x {stream_seconds:g} s (median [min-max] frames/s decoded)\n")
    print("| transport | frames/s | ratio to websocket | CPU us / frame, both processes |")
    print("|---|---:|---:|---:|")
    for name, key in (("zenoh, every frame (lossless publisher, queue subscription, consumer decodes each)", "every"),
                      ("websocket (every frame)", "websocket"),
                      ("zenoh, latest-only (drop publisher, ring of 1, decode on take)", "latest")):
        fps = stream[key]
        per_round = [f / w for f, w in zip(fps, stream["websocket"], strict=True)]
        cpu = f"{np.median(stream[key + '_cpu']) * 1e6:.0f}" if key + "_cpu" in stream else "-"
        print(f"| {name} | {np.median(fps):,.0f} [{min(fps):,.0f}-{max(fps):,.0f}] | "
              f"{np.median(per_round):.2f} [{min(per_round):.2f}-{max(per_round):.2f}] | {cpu} |")
    if overflowed:
        print(f"\n{overflowed} of {rounds} rounds dropped: the every-frame consumer's queue "
              f"of {STREAM_QUEUE} overflowed (it fell behind)")
    print(f"\nlatest-only: the sender published {np.median(stream['published']):,.0f} frames/s meanwhile; the "
          "consumer decodes only the newest when it comes back for one (a camera consumer's mode, not a "
          f"throughput mode); {np.median(stream['shared_memory']):.0%} of the frames it took came through shared memory")
    print("\n## Targets\n")
    print("| target | measured | met |")
    print("|---|---:|:-:|")
    for name, value, ok in (
        ("zenoh stream p50 <= 0.35 ms", f"{z50:.3f} ms", z50 <= 0.35),
        ("zenoh stream p99 <= 1.5 ms", f"{z99:.3f} ms", z99 <= 1.5),
        ("zenoh stream p50 / websocket p50 <= 1.0", f"{z50 / ws_p50:.2f}", z50 <= ws_p50),
        ("stream zenoh / websocket >= 2 (median round)", f"{ratio:.2f}", ratio >= 2),
    ):
        print(f"| {name} | {value} | {'yes' if ok else 'NO'} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--serve", choices=("zenoh", "websocket"), help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--blocks", type=int, default=10)
    parser.add_argument("--calls", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=15,
                        help="interleaved camera-stream rounds (the ratio is their median; one 0.5 s window on a "
                             "shared machine swings by +-30 %%)")
    parser.add_argument("--stream-seconds", type=float, default=0.5, help="length of one stream window")
    args = parser.parse_args()
    if args.serve == "zenoh":
        serve_zenoh(args.port)
    elif args.serve == "websocket":
        serve_websocket(args.port)
    else:
        run(args.blocks, args.calls, args.rounds, args.stream_seconds)


if __name__ == "__main__":
    main()
