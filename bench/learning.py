"""Benchmark the learned components in-process: inference latency per chunk and training throughput.

Rows: policy chunk latency (p50, p99; 10 Euler steps, the full observation -> chunk path including the
spec check) for the ``state`` and ``rgb`` configs at batch 1 and 8; value-model scoring latency
(8 flow samples averaged); training samples/s for both configs. Target from the issue: ``state``,
batch 1, p50 <= 2 ms in-process on this CPU; a 3,000-step, batch-256 ``state`` run should take ~10 s.

    python bench/learning.py [--threads 1] [--latency-calls 300] [--train-steps 200] [--bus-only]

Also the chunk latency through a policy-server process (``bench/policy_call.py``): one client in
blocks interleaved with in-process blocks, an openpi-style websocket server of the same checkpoint
and bench/bus.py's bare round trip (the ms the bus adds to the server's own model time, from its
``info``: target <= that round trip, measured in the same run), in-process calls after an idle gap
(what a server's forward pass always follows), then 8 concurrent clients; ``--sim`` adds the sim
experiments of ``bench/learning_sim.py`` (BC success vs number of demos, each skill's success from
perturbed starts, the value model's trigger accuracy).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.learning import (
    ArrayWindows,
    FlowPolicy,
    ModelConfig,
    TrainConfig,
    ValueModel,
    ValueModelConfig,
    train,
)
from services.learning.features import ACTION, ACTION_IS_PAD, OBJECTS, STATE, image_key

PROPRIO, OBJECTS_DIM, HORIZON, ACTION_DIM, SIZE = 9, 14, 16, 7, 96
INSTRUCTION = "stack the red cube on the green cube, then the blue cube on the red cube"
TARGET_STATE_P50_MS = 2.0
REFERENCE_3000_STEPS_S = 10.0


@dataclass(frozen=True)
class Row:
    metric: str
    config: str
    batch: int
    value: float
    unit: str
    target: str = ""
    ratio: str = ""  # value / target where a target exists (<= 1 meets a "<=" target)


def synthetic_windows(count: int, images: bool, seed: int = 0) -> ArrayWindows:
    rng = np.random.default_rng(seed)
    arrays = {
        STATE: rng.standard_normal((count, PROPRIO)).astype(np.float32),
        OBJECTS: rng.standard_normal((count, OBJECTS_DIM)).astype(np.float32),
        ACTION: rng.standard_normal((count, HORIZON, ACTION_DIM)).astype(np.float32),
        ACTION_IS_PAD: np.zeros((count, HORIZON), dtype=bool),
    }
    if images:
        for camera in ("front", "wrist"):
            arrays[image_key(camera)] = rng.integers(0, 256, (count, SIZE, SIZE, 3), dtype=np.uint8)
    return ArrayWindows(arrays, [INSTRUCTION] * count)


def model_config(obs_mode: str, value: bool = False) -> ModelConfig:
    # The hashed text encoder keeps the bench free of the sentence model's load time; inference cost is
    # the same either way because every known instruction's embedding is cached.
    cls = ValueModelConfig if value else ModelConfig
    return cls(obs_mode=obs_mode, proprio_dim=PROPRIO, objects_dim=OBJECTS_DIM, text_encoder="hashed")


def observation(windows: ArrayWindows, index: int, obs_mode: str) -> dict:
    window = windows[index]
    cameras = {c: window[image_key(c)] for c in ("front", "wrist")} if obs_mode != "state" else {}
    return {"cameras": cameras, "state": {"proprio": window[STATE], "objects": window[OBJECTS]},
            "instruction": INSTRUCTION}


def percentiles_ms(call: Callable[[], object], calls: int, warmup: int = 10) -> tuple[float, float]:
    for _ in range(warmup):
        call()
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return float(np.percentile(times, 50) * 1e3), float(np.percentile(times, 99) * 1e3)


def latency_rows(calls: int) -> list[Row]:
    rows = []
    for obs_mode in ("state", "rgb"):
        windows = synthetic_windows(8, images=obs_mode != "state")
        torch.manual_seed(0)
        policy = FlowPolicy(model_config(obs_mode)).eval()
        value = ValueModel(model_config(obs_mode, value=True)).eval()
        n = calls if obs_mode == "state" else max(20, calls // 5)
        for batch in (1, 8):
            observations = [observation(windows, i, obs_mode) for i in range(batch)]
            p50, p99 = percentiles_ms(partial(policy.sample_batch, observations), n)
            target = TARGET_STATE_P50_MS if (obs_mode, batch) == ("state", 1) else None
            rows.append(Row("policy chunk p50", obs_mode, batch, p50, "ms", f"<= {target}" if target else "",
                            f"{p50 / target:.2f}" if target else ""))
            rows.append(Row("policy chunk p99", obs_mode, batch, p99, "ms"))
            chunks = windows.arrays[ACTION][:batch]
            p50, p99 = percentiles_ms(partial(value.score_batch, observations, chunks), n)
            rows.append(Row("value score p50 (8 samples)", obs_mode, batch, p50, "ms"))
            rows.append(Row("value score p99 (8 samples)", obs_mode, batch, p99, "ms"))
    return rows


def training_rows(steps: int, threads: int) -> list[Row]:
    rows = []
    for obs_mode, batch_size, run_steps in (("state", 256, steps), ("rgb", 64, max(5, steps // 10))):
        windows = synthetic_windows(1024 if obs_mode == "state" else 256, images=obs_mode != "state")
        config = TrainConfig(steps=run_steps, batch_size=batch_size, progress=False, num_threads=threads,
                             warmup_steps=0, log_every=run_steps)
        with tempfile.TemporaryDirectory() as out:
            result = train(windows, config, out, model_config=model_config(obs_mode))
        rows.append(Row("train samples/s", obs_mode, batch_size, result.samples_per_second, "samples/s"))
        if obs_mode == "state":
            projected = 3000 * batch_size / result.samples_per_second
            rows.append(Row("3000 steps x 256 (projected)", obs_mode, batch_size, projected, "s",
                            f"~{REFERENCE_3000_STEPS_S:.0f} (spike MLP)", f"{projected / REFERENCE_3000_STEPS_S:.2f}"))
    return rows


def bus_latency_rows(args: argparse.Namespace) -> list[Row]:
    """Chunk latency through a policy server process: the bus, beside an openpi-style websocket server of
    the same checkpoint and the bare round trip (bench/policy_call.py)."""
    from policy_call import COOL_GAP_S, policy_call_timings

    windows = synthetic_windows(512, images=False)
    with tempfile.TemporaryDirectory() as out:
        config = TrainConfig(steps=20, batch_size=64, progress=False, num_threads=args.threads, warmup_steps=0)
        path = train(windows, config, out, model_config=model_config("state")).checkpoint_path
        t = policy_call_timings(str(path), args.latency_calls, lambda: observation(windows, 0, "state"))
    base = t["in-process"].p50
    bus_adds = t["bus"].p50 - t["bus model"].p50
    ws_adds = t["websocket"].p50 - t["websocket model"].p50
    shown = [
        ("in-process", "in-process", 1, ""),
        ("in-process cooled", f"in-process, {COOL_GAP_S * 1e3:g} ms idle before each", 1, ""),
        ("bus model", f"policy server's model time, batch wait + forward (its last {t['bus model'].requests} "
                      "requests)", 1, ""),
        ("bus", "bus (1 client)", 1,
         f"target: bus adds ({bus_adds:.2f} ms over its server's model time) <= bare round trip "
         f"({t['bare round trip'].p50:.2f} ms): {'yes' if bus_adds <= t['bare round trip'].p50 else 'NO'}; "
         f"{t['bus'].p50 / t['websocket'].p50:.2f} x websocket"),
        ("websocket model", f"websocket server's model time, forward (its last {t['websocket model'].requests} "
                            "requests)", 1, ""),
        ("websocket", "openpi-style websocket server, same checkpoint (1 client)", 1,
         f"websocket adds {ws_adds:.2f} ms to its server's model time"),
        ("bare round trip", "bare round trip (bench/bus.py's zenoh server, fixed reply, 55 kB request)", 1, ""),
        ("bus 8 clients", "bus (8 concurrent clients)", 8, ""),
    ]
    return [Row(f"policy chunk p50 / p99 ms, {label}", "state", batch, t[key].p50, "ms",
                f"p99 {t[key].p99:.2f}" + (f"; {note}" if note else ""),
                "-" if key == "bare round trip" else f"{t[key].p50 / base:.2f} x in-process")
            for key, label, batch, note in shown]


def markdown(rows: list[Row]) -> str:
    lines = ["| metric | config | batch | value | unit | target | ratio |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        shown = f"{r.value:.3f}" if r.value < 100 else f"{r.value:,.0f}"
        lines.append(f"| {r.metric} | {r.config} | {r.batch} | {shown} | {r.unit} | {r.target} | {r.ratio} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (the CPU is shared)")
    parser.add_argument("--latency-calls", type=int, default=300, help="timed calls per state row (rgb: 1/5)")
    parser.add_argument("--train-steps", type=int, default=200, help="timed steps of the state run (rgb: 1/10)")
    parser.add_argument("--bus-only", action="store_true", help="only the rows through a policy-server process")
    parser.add_argument("--sim", action="store_true",
                        help="also the sim experiments: BC success vs demos, skills, value triggers (~20 min)")
    parser.add_argument("--sim-dir", default="runs/bench-learning", help="where the sim experiments keep data")
    parser.add_argument("--sim-steps", type=int, default=3000, help="training steps of each sim-experiment model")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rows = [] if args.bus_only else latency_rows(args.latency_calls) + training_rows(args.train_steps, args.threads)
    rows += bus_latency_rows(args)
    print(f"torch {torch.__version__}, {args.threads} thread(s), CPU\n")
    print(markdown(rows))
    if args.sim:
        from learning_sim import sim_rows

        print("\n" + "\n".join(sim_rows(Path(args.sim_dir), args.sim_steps)))


if __name__ == "__main__":
    main()
