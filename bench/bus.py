"""Benchmark: the policy call and a camera stream over the bus vs an openpi-style websocket.

Both transports carry the same typed messages through the same codec, so the comparison is
transport only. Latency is measured in interleaved blocks (zenoh, websocket, in-process,
repeat) so machine noise hits all three alike.

    python bench/bus.py [--blocks 10] [--calls 300] [--stream-seconds 2]
"""

from __future__ import annotations

import argparse
import asyncio
import subprocess
import sys
import threading
import time

import numpy as np

from shared.bus import Bus, BusConfig
from shared.messages import (
    ActionChunk,
    Command,
    Observation,
    PolicyRequest,
    Reply,
    decode,
    encode,
)

RUN_ID = "bench-bus"
REPLY_ACTIONS = np.zeros((16, 7), np.float32)


def make_request() -> PolicyRequest:
    rng = np.random.default_rng(0)
    cams = {name: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8) for name in ("front", "wrist")}
    obs = Observation(robot_id="r0", step=0, time=0.0, cameras=cams,
                      state={"proprio": rng.standard_normal(20).astype(np.float32)})
    return PolicyRequest(observation=obs, instruction="stack the cubes")


def make_frame(step: int) -> Observation:
    return Observation(robot_id="cam", step=step, time=step * 0.1,
                       cameras={"front": np.full((96, 96, 3), step % 255, np.uint8)})


def policy_handler(request: PolicyRequest) -> ActionChunk:
    return ActionChunk(actions=REPLY_ACTIONS, source="policy", checkpoint="bench")


# --- servers (run in a child process) -------------------------------------------------------

def serve_zenoh(port: int) -> None:
    bus = Bus(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)), RUN_ID)
    bus.serve(bus.keys.policy("bench"), policy_handler, PolicyRequest, "policy")
    frames = bus.publisher(bus.keys.obs("cam"), lossless=False, express=False)

    def stream(command: Command) -> Reply:
        def run() -> None:
            deadline = time.monotonic() + float(command.args["seconds"])
            step = 0
            while time.monotonic() < deadline:
                frames.put(make_frame(step))
                step += 1
        threading.Thread(target=run, daemon=True).start()
        return Reply(data={})

    bus.serve(bus.keys.service_op("bench", "0", "stream"), stream, Command, "bench")
    print("ready", flush=True)
    threading.Event().wait()


def serve_websocket(port: int) -> None:
    import websockets.asyncio.server as ws_server

    async def handle(ws) -> None:
        async for data in ws:
            message = decode(data)
            if isinstance(message, Command):
                deadline = time.monotonic() + float(message.args["seconds"])
                step = 0
                while time.monotonic() < deadline:
                    await ws.send(encode(make_frame(step)))
                    step += 1
                await ws.send(encode(Reply(data={"done": True})))
            else:
                await ws.send(encode(policy_handler(message)))

    async def main() -> None:
        async with ws_server.serve(handle, "127.0.0.1", port, compression=None, max_size=None):
            print("ready", flush=True)
            await asyncio.Future()

    asyncio.run(main())


# --- clients --------------------------------------------------------------------------------

def percentiles(samples: list[float]) -> tuple[float, float]:
    arr = np.asarray(samples) * 1e3
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def timed_calls(call, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        call()
        out.append(time.perf_counter() - t0)
    return out


def start_server(kind: str, port: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, __file__, "--serve", kind, "--port", str(port)],
                            stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "ready" not in line:
        raise RuntimeError(f"{kind} server failed to start")
    return proc


def free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def zenoh_stream_fps(bus: Bus, seconds: float) -> float:
    count = [0]
    first_last = [0.0, 0.0]

    def on_frame(_frame: Observation) -> None:
        now = time.perf_counter()
        if count[0] == 0:
            first_last[0] = now
        first_last[1] = now
        count[0] += 1

    bus.on_message(bus.keys.obs("cam"), Observation, on_frame)
    time.sleep(0.3)
    bus.client(bus.keys.service_op("bench", "0", "stream"), Reply, "bench").call(
        Command(name="stream", args={"seconds": seconds}))
    time.sleep(seconds + 0.5)
    return (count[0] - 1) / max(first_last[1] - first_last[0], 1e-9)


def websocket_stream_fps(ws, seconds: float) -> float:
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
    return (count - 1) / max(last - first, 1e-9)


def run(blocks: int, calls: int, stream_seconds: float) -> None:
    from websockets.sync.client import connect

    zport, wport = free_port(), free_port()
    servers = [start_server("zenoh", zport), start_server("websocket", wport)]
    try:
        request = make_request()
        with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{zport}",), listen=("tcp/127.0.0.1:0",)), RUN_ID) as bus, \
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
            zfps = zenoh_stream_fps(bus, stream_seconds)
            wfps = websocket_stream_fps(ws, stream_seconds)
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
    z50, z99 = percentiles(samples["zenoh stream (pub/sub + correlation id, express)"])
    print("\n## Camera stream: 96x96x3 uint8 Observation messages, sender -> receiver process\n")
    print("| transport | frames/s | ratio to websocket |")
    print("|---|---:|---:|")
    print(f"| zenoh | {zfps:,.0f} | {zfps / wfps:.2f} |")
    print(f"| websocket | {wfps:,.0f} | 1.00 |")
    print("\n## Targets\n")
    print("| target | measured | met |")
    print("|---|---:|:-:|")
    for name, value, ok in (
        ("zenoh stream p50 <= 0.35 ms", f"{z50:.3f} ms", z50 <= 0.35),
        ("zenoh stream p99 <= 1.5 ms", f"{z99:.3f} ms", z99 <= 1.5),
        ("zenoh stream p50 / websocket p50 <= 1.0", f"{z50 / ws_p50:.2f}", z50 <= ws_p50),
        ("stream zenoh / websocket >= 2", f"{zfps / wfps:.2f}", zfps >= 2 * wfps),
    ):
        print(f"| {name} | {value} | {'yes' if ok else 'NO'} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--serve", choices=("zenoh", "websocket"), help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--blocks", type=int, default=10)
    parser.add_argument("--calls", type=int, default=300)
    parser.add_argument("--stream-seconds", type=float, default=2.0)
    args = parser.parse_args()
    if args.serve == "zenoh":
        serve_zenoh(args.port)
    elif args.serve == "websocket":
        serve_websocket(args.port)
    else:
        run(args.blocks, args.calls, args.stream_seconds)


if __name__ == "__main__":
    main()
