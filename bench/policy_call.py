"""The policy call through a server process, side by side with what it is judged against (rows of
``bench/learning.py``).

* **bus**: the policy server (``python -m services.policy``) and its :class:`PolicyClient`, as the
  shooter calls it; then 8 concurrent clients.
* **websocket**: an openpi-style asyncio websocket + msgpack server of the same checkpoint, running the
  policy server's request path (observation dict, spec check, noise draw, one forward pass) on its
  event loop, with the same codec and torch threads.
* **bare round trip**: ``bench/bus.py``'s zenoh server, whose handler returns a fixed chunk, on its
  55 kB policy request: the foundation's round trip that issue 5's target for the bus overhead refers to.
* **in-process**: the model's ``sample`` back to back, and after ``COOL_GAP_S`` of idle time each.

All run in interleaved blocks of ``block`` calls (machine noise hits each alike; a block long enough
that the first calls after a switch, on cold caches, do not set the median). Both servers report their
own model time (batch wait + forward; the websocket server has no batch), so what a transport adds to
a call is the caller's latency minus its server's model time. On this shared VM a forward pass that
follows an idle gap runs up to ~2x slower than back-to-back ones, whether the gap is slept or
busy-waited (other tenants evict the weights from the caches meanwhile), and a server's forward always
follows one; so "adds" is not the caller's latency minus the back-to-back in-process figure.

    python bench/policy_call.py --serve-websocket CHECKPOINT --port PORT   # the websocket server alone
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import bus as bench_bus  # bench/bus.py: the bare server, the websocket server loop, the timing helpers
import numpy as np

from services.serving.clients import PolicyClient, to_observation
from shared.bus import Bus, BusConfig
from shared.keys import Keys
from shared.messages import ActionChunk, Command, PolicyRequest, Reply, decode, encode
from shared.ports import free_port

COOL_GAP_S = 0.002  # idle time before each call of the "cooled" in-process row
RUN_ID = "bench-policy-call"
TASK = "stack3"
NOISE_SCALE = 1.0  # the policy server's default noise_scale, so both servers draw alike
TORCH_THREADS = 1  # the policy server's default torch_threads


@dataclass(frozen=True)
class Timing:
    p50: float  # ms
    p99: float  # ms
    requests: int = 0  # a server's model time: over how many of its last requests (warm-up calls included)


def _ms(samples: list[float]) -> Timing:
    return Timing(*bench_bus.percentiles(samples))


def serve_websocket_policy(checkpoint: str, port: int) -> None:
    """An openpi-style policy server of ``checkpoint``: one asyncio websocket, each message a
    PolicyRequest answered with an ActionChunk; a Command answers with its model time."""
    import torch

    from services.learning import load_checkpoint
    from services.serving.chunks import check_against, observation_dict, sample_chunks
    from services.serving.server import RecentLatencies

    torch.set_num_threads(TORCH_THREADS)
    model = load_checkpoint(checkpoint, kind="policy").eval()
    rng = np.random.default_rng(0)
    model_time = RecentLatencies()

    def infer(request: PolicyRequest) -> ActionChunk:
        obs = observation_dict(request.observation, request.instruction)
        check_against(model, obs)
        noise = (rng.standard_normal(model.noise_shape) * NOISE_SCALE).astype(np.float32)
        started = time.perf_counter()
        chunk = sample_chunks(model, [(obs, noise)])[0]
        model_time.add(time.perf_counter() - started)
        return ActionChunk(actions=chunk, source="policy", checkpoint=model.checkpoint_id or checkpoint)

    async def handle(ws) -> None:
        async for data in ws:
            message = decode(data)
            if isinstance(message, Command):
                reply = Reply(data={"model_latency": model_time.summary()})
            elif isinstance(message, PolicyRequest):
                reply = infer(message)
            else:
                raise TypeError(f"the websocket policy server takes a PolicyRequest or a Command, not {type(message).__name__}")
            await ws.send(encode(reply))

    bench_bus.run_websocket_server(handle, port)


def policy_call_timings(checkpoint: str, calls: int, make_obs: Callable[[], dict],
                        block: int = 100) -> dict[str, Timing]:
    """p50 / p99 ms of every way of calling the policy above, keyed: ``in-process``, ``in-process cooled``,
    ``bus``, ``bus model``, ``websocket``, ``websocket model``, ``bare round trip``, ``bus 8 clients``."""
    from websockets.sync.client import connect

    from services.learning import load_checkpoint

    policy = load_checkpoint(checkpoint, kind="policy").eval()
    obs = make_obs()
    instruction = obs["instruction"]
    bare_request = bench_bus.make_request()

    port, ws_port, bare_port = free_port(), free_port(), free_port()
    server_log = tempfile.TemporaryFile(mode="w+")
    servers = [subprocess.Popen([sys.executable, "-m", "services.policy", "--run-id", RUN_ID, "--checkpoint",
                                 checkpoint, "--listen", f"tcp/127.0.0.1:{port}", "--task", TASK],
                                stdout=subprocess.DEVNULL, stderr=server_log)]
    try:
        servers.append(bench_bus.start_ready([__file__, "--serve-websocket", checkpoint, "--port", str(ws_port)],
                                             "websocket policy server"))
        servers.append(bench_bus.start_server("zenoh", bare_port))  # the bare round trip
        endpoints = (f"tcp/127.0.0.1:{port}", f"tcp/127.0.0.1:{bare_port}")
        with Bus(BusConfig(connect=endpoints, listen=("tcp/127.0.0.1:0",)), RUN_ID) as bus, \
                connect(f"ws://127.0.0.1:{ws_port}", compression=None, max_size=None) as ws:
            bare = Keys(bench_bus.RUN_ID).policy("bench")  # bench/bus.py's server keeps its own run id
            clients = [PolicyClient(bus, bus.keys.policy(TASK)) for _ in range(8)]
            bare_client = bus.client(bare, ActionChunk, "policy", timeout=5.0, transport="stream")
            if not clients[0].wait_available(bench_bus.START_TIMEOUT_S):
                server_log.seek(0)
                raise RuntimeError(f"the policy server did not come up; its log ends:\n{server_log.read()[-2000:]}")
            if not bare_client.wait_available(bench_bus.START_TIMEOUT_S):
                raise RuntimeError("bench/bus.py's zenoh server is not reachable")

            def ws_call(message: Command | None = None) -> object:
                # the request is built from the observation dict on every call, as PolicyClient.sample does
                ws.send(encode(message or PolicyRequest(observation=to_observation(obs), instruction=instruction)))
                return decode(ws.recv())

            variants: dict[str, Callable[[], object]] = {
                "in-process": lambda: policy.sample(obs),
                "bus": lambda: clients[0].sample(obs),
                "websocket": ws_call,
                "bare round trip": lambda: bare_client.call(bare_request),
            }
            for c in clients:
                bench_bus.timed_calls(lambda c=c: c.sample(obs), 20)
            for call in variants.values():
                bench_bus.timed_calls(call, 20)
            samples: dict[str, list[float]] = {name: [] for name in [*variants, "in-process cooled"]}
            for b in range(max(1, calls // block)):
                order = list(variants) if b % 2 == 0 else list(variants)[::-1]
                for name in order:
                    samples[name] += bench_bus.timed_calls(variants[name], block)
                samples["in-process cooled"] += bench_bus.timed_calls(variants["in-process"], block // 2,
                                                                      gap_s=COOL_GAP_S)
            served = bus.client(bus.keys.service_op("policy", "0", "info"), Reply, "policy").call(
                Command(name="info")).data["model_latency"]
            ws_served = ws_call(Command(name="info")).data["model_latency"]
            out = {name: _ms(s) for name, s in samples.items()}
            out["bus model"] = Timing(served["p50_ms"], served["p99_ms"], served["requests"])
            out["websocket model"] = Timing(ws_served["p50_ms"], ws_served["p99_ms"], ws_served["requests"])

            concurrent: list[float] = []
            per_client = calls // len(clients) + 1

            def hammer(client: PolicyClient) -> None:
                concurrent.extend(bench_bus.timed_calls(lambda: client.sample(obs), per_client))

            threads = [threading.Thread(target=hammer, args=(c,)) for c in clients]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            out["bus 8 clients"] = _ms(concurrent)
    finally:
        server_log.close()
        for proc in servers:
            proc.terminate()
        for proc in servers:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--serve-websocket", metavar="CHECKPOINT", required=True,
                        help="serve this policy checkpoint over an openpi-style websocket")
    parser.add_argument("--port", type=int, required=True)
    args = parser.parse_args()
    serve_websocket_policy(args.serve_websocket, args.port)


if __name__ == "__main__":
    main()
