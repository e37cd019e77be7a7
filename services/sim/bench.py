"""Lock-step over the bus vs in-process ``Env.step`` (for ``bench/sim.py``), measured side by side.

A sim service runs as its own process with state-only observations; this process drives it one
action per ``step`` request (true lock-step), and drives an in-process Env with the same actions,
interleaved in blocks so machine noise hits both alike.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from shared.bus import Bus, BusConfig
from shared.ports import free_port
from shared.robot import RemoteRobot
from sim.env import Env
from sim.experts.rollout import run_task_demo

BLOCKS = 5


def _expert_actions(task: str, steps: int) -> np.ndarray:
    env = Env(task, cameras=())
    actions: list[np.ndarray] = []
    run_task_demo(env, 0, on_frame=lambda obs, action, stage: actions.append(action))
    return np.asarray((actions * (1 + steps // max(len(actions), 1)))[:steps], np.float32)


def lockstep_rates(task: str, steps: int = 100) -> dict[str, float]:
    """Control steps/s: ``bus`` (one action per request), ``bus_chunk8`` and ``in_process``."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "services.sim", "--run-id", "bench-sim", "--task", task,
                             "--cameras", "", "--listen", f"tcp/127.0.0.1:{port}", "--publish-frames"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    actions = _expert_actions(task, steps)
    env = Env(task, cameras=())
    timings: dict[str, float] = {"bus": 0.0, "bus_chunk8": 0.0, "in_process": 0.0}
    try:
        with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",)), "bench-sim") as bus:
            robot = RemoteRobot(bus, "r0")
            if not robot.wait_available(60):
                raise RuntimeError("the sim service did not come up")
            for _ in range(BLOCKS):
                robot.reset(0)
                started = time.perf_counter()
                for action in actions:
                    robot.step(action[None])
                timings["bus"] += time.perf_counter() - started
                robot.reset(0)
                started = time.perf_counter()
                for i in range(0, len(actions), 8):
                    robot.step(actions[i:i + 8])
                timings["bus_chunk8"] += time.perf_counter() - started
                env.reset(seed=0)
                started = time.perf_counter()
                for action in actions:
                    env.step(action)
                timings["in_process"] += time.perf_counter() - started
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        env.close()
    return {name: BLOCKS * len(actions) / seconds for name, seconds in timings.items()}
