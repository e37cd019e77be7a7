"""Simulator benchmark: ``python bench/sim.py [--quick]``.

In one run, per registered task (``--tasks a,b`` for some; the deformable-sponge scenes are the
slow ones, so their raw and ``Env.step`` rates are the rows to watch):

* raw MuJoCo: the physics substeps of one recorded expert trajectory replayed with bare ``mj_step``
  calls on the very mocap/finger targets the Env computed (bit-identical physics, nothing else),
* ``Env.step`` on the same actions and substeps, rendering off, and the ratio (target >= 0.8),
* offscreen rendering frames/s of each default camera at the default resolution,
* the wall time of a 300-step expert demonstration with both cameras at 96 x 96 written through
  the dataset writer, as ``skillshot demos`` does (target <= 20 s),
* lock-step over the bus (``services.sim.bench``): a sim service process driven one action per
  request, against in-process ``Env.step`` in the same run (target >= 0.5 x).

Prints a markdown table. Physics timings are CPU time, best of several interleaved repeats, to damp
the noise of a shared machine; rendering and the demo are wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from services.sim.bench import lockstep_rates  # noqa: E402
from sim.env import Env  # noqa: E402
from sim.experts.rollout import run_task_demo  # noqa: E402
from sim.registry import TASKS  # noqa: E402
from sim.spec import CAMERA_NAMES, DEFAULT_RESOLUTION  # noqa: E402

DEMO_STEPS = 300
TRAJECTORY_STEPS = 150
REPEATS = 9
RENDER_FRAMES = 60


def _best(fn: Callable[[], float], repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def _best_pair(fn_a: Callable[[], float], fn_b: Callable[[], float], repeats: int) -> tuple[float, float]:
    """Best of ``repeats`` for two timings, interleaved so both see the same background load."""
    a, b = [], []
    for _ in range(repeats):
        a.append(fn_a())
        b.append(fn_b())
    return min(a), min(b)


def expert_actions(env: Env, seed: int, steps: int) -> list[np.ndarray]:
    """Actions of one expert demonstration, padded by holding the last one (contacts stay realistic)."""
    actions: list[np.ndarray] = []
    run_task_demo(env, seed, on_frame=lambda obs, action, stage: actions.append(action))
    while len(actions) < steps:
        actions.append(actions[-1])
    return actions[:steps]


def record_segments(env: Env, seed: int, actions: list[np.ndarray]) -> list:
    """The exact mocap/ctrl targets ``Env.step`` feeds MuJoCo for these actions (one per segment)."""
    env.reset(seed=seed)
    env.physics.segment_log = log = []
    try:
        for a in actions:
            env.step(a)
    finally:
        env.physics.segment_log = None
    return log


def time_raw_mj_step(env: Env, seed: int, segments: list) -> float:
    """CPU seconds to replay the same substeps with bare ``mj_step`` calls, targets written directly.

    The physics is bit-identical to the Env run (same targets, same substeps), so the Env/raw ratio
    isolates the Env's own overhead. CPU time, not wall time: the machine is shared.
    """
    env.reset(seed=seed)
    m, d, mocap = env.physics.model, env.physics.data, env.physics.mocap_id
    start = time.process_time()
    for pos, quat, ctrl, nstep in segments:
        d.mocap_pos[mocap] = pos
        d.mocap_quat[mocap] = quat
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d, nstep=nstep)
    return time.process_time() - start


def time_env_step(env: Env, seed: int, actions: list[np.ndarray]) -> float:
    """CPU seconds for ``Env.step`` over the same actions (validation, control, predicates, obs)."""
    env.reset(seed=seed)
    start = time.process_time()
    for a in actions:
        env.step(a)
    return time.process_time() - start


def render_fps(task: str) -> dict[str, float]:
    env = Env(task, cameras=CAMERA_NAMES, resolution=DEFAULT_RESOLUTION)
    env.reset(seed=0)
    fps = {}
    for camera in CAMERA_NAMES:
        env._renderer.render(camera)  # warm-up: first frame compiles shaders

        def run(camera: str = camera) -> float:
            start = time.perf_counter()
            for _ in range(RENDER_FRAMES):
                env._renderer.render(camera)
            return time.perf_counter() - start

        fps[camera] = RENDER_FRAMES / _best(run, 2)
    env.close()
    return fps


def demo_seconds(task: str, steps: int = DEMO_STEPS) -> tuple[float, float]:
    """(wall, CPU) seconds to generate and write ``steps`` expert frames with two 96 x 96 cameras.

    CPU time covers all of this process's threads (the software renderer's and encoder's too), so
    it can exceed wall time; unlike wall time it barely moves when other jobs share the machine.
    """
    from shared.dataset import DatasetWriter
    from sim.features import build_features, frame_from

    env = Env(task, cameras=CAMERA_NAMES, resolution=96)
    with tempfile.TemporaryDirectory() as tmp:
        writer = DatasetWriter.create(Path(tmp) / "ds", fps=10, features=build_features(env.task, env.cameras, (96, 96)))
        start, start_cpu = time.perf_counter(), time.process_time()
        written, seed = 0, 0
        while written < steps:
            writer.begin_episode(task=env.task.instruction, kind="demo")
            frames: list[dict] = []

            def record(obs, action, stage, frames=frames):
                frames.append(frame_from(obs, action, stage, "expert"))

            outcome = run_task_demo(env, seed, on_frame=record)
            for frame in frames[: steps - written]:
                writer.add_frame(frame)
            written += min(len(frames), steps - written)
            writer.commit_episode(outcome={"success": outcome["success"], "progress": outcome["progress"]})
            seed += 1
        elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
        writer.close()
    env.close()
    return elapsed, cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one repeat, shorter trajectories")
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma list of registered tasks (default: all)")
    args = parser.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    unknown = set(tasks) - set(TASKS)
    if unknown:
        parser.error(f"unknown tasks {sorted(unknown)}; registered: {sorted(TASKS)}")
    repeats = 1 if args.quick else REPEATS
    steps = TRAJECTORY_STEPS // 3 if args.quick else TRAJECTORY_STEPS
    rows = []
    for task in tasks:
        env = Env(task, cameras=())
        actions = expert_actions(env, seed=0, steps=steps)
        substeps = steps * env.physics.substeps
        segments = record_segments(env, 0, actions)
        time_raw_mj_step(env, 0, segments), time_env_step(env, 0, actions)  # warm caches before timing
        raw, stepped = _best_pair(lambda env=env, segments=segments: time_raw_mj_step(env, 0, segments),
                                  lambda env=env, actions=actions: time_env_step(env, 0, actions), repeats)
        fps = render_fps(task)
        scale = 3 if args.quick else 1
        demo = tuple(x * scale for x in demo_seconds(task, DEMO_STEPS // scale))
        bus = lockstep_rates(task)
        rows.append((task, env.physics.substeps, substeps / raw, substeps / stepped, raw / stepped, fps, demo, bus,
                     steps / stepped))
        env.close()
    print("\n| scene | substeps/step | raw mj_step (steps/s) | Env.step (substeps/s) | Env/raw (>= 0.8) "
          "| Env.step (control steps/s) | render front (fps) | render wrist (fps) | 300-step demo, 2x96² wall / CPU (s, <= 20) "
          "| lock-step bus, 1 action / 8 actions per request (steps/s) | bus / in-process Env.step (>= 0.5) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for task, sub, raw_rate, env_rate, ratio, fps, demo, bus, ctrl_rate in rows:
        print(f"| {task} | {sub} | {raw_rate:,.0f} | {env_rate:,.0f} | {ratio:.2f} | {ctrl_rate:,.0f} "
              f"| {fps['front']:.0f} | {fps['wrist']:.0f} | {demo[0]:.1f} / {demo[1]:.1f} "
              f"| {bus['bus']:,.0f} / {bus['bus_chunk8']:,.0f} | {bus['bus'] / bus['in_process']:.2f} |")
    ok = all(r[4] >= 0.8 and r[6][0] <= 20.0 and r[7]["bus"] >= 0.5 * r[7]["in_process"] for r in rows)
    print(f"\ntargets {'met' if ok else 'NOT met'}: Env/raw >= 0.8, 300-step two-camera demo <= 20 s, "
          "lock-step bus >= 0.5 x in-process Env.step (wall time, interleaved)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
