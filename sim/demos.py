"""``skillshot demos``: generate scripted-expert task or skill demonstrations into a dataset.

    skillshot demos --task stack3 --n 50 --out data/stack3_demos --seed 0
    skillshot demos --task drawer --n 30 --kind skill --stage close_drawer --out data/drawer_skills

Episode ``i`` uses seed ``S + i``, so a run is reproducible and two runs with disjoint seed ranges
never share a scene. Task demos are recorded from ``env.reset(seed)`` (kind "demo"); skill demos
start from a perturbed/failure state (``sim.experts.perturb``) and are recorded under the stage's
description as their task string (kind "skill-demo"). Without ``--stage``, skill demos cycle
through the task's stages. Unsuccessful demonstrations are discarded unless ``--keep-failures``.

Episodes go to the LeRobot-v3 dataset writer (``shared.dataset``) through ``open_sink``, the one
place that knows the storage format. With ``--workers N`` the episodes run in N spawned processes,
each with its own Env, and are written here in seed order: an episode depends only on its seed, so
the dataset is the same whatever N.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from tqdm import tqdm

from sim.env import Env
from sim.experts.perturb import FAULTS
from sim.experts.rollout import SKILL_HOLD_STEPS, run_skill_demo, run_task_demo
from sim.features import build_features, frame_from
from sim.registry import TASKS
from sim.spec import CAMERA_NAMES, DEFAULT_CONTROL_HZ, DEFAULT_RESOLUTION

ROBOT_TYPE = "floating_gripper"
CONTROL_SOURCE = "expert"


def open_sink(out: Path, fps: int, features: dict[str, dict[str, Any]]):
    """A dataset writer at ``out``: created if absent, appended to if it already holds a dataset."""
    from shared.dataset import DatasetWriter

    if (out / "meta" / "info.json").exists():
        writer = DatasetWriter.open(out)
        if {k: v["shape"] for k, v in features.items()} != {k: writer.features[k]["shape"] for k in features}:
            writer.close()
            raise SystemExit(f"demos: {out} holds a dataset with other features; use a new --out")
        return writer
    return DatasetWriter.create(out, fps=fps, features=features, robot_type=ROBOT_TYPE)


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="skillshot demos", description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", required=True, choices=sorted(TASKS))
    parser.add_argument("--n", type=int, default=10, help="number of episodes to attempt")
    parser.add_argument("--kind", choices=("task", "skill"), default="task")
    parser.add_argument("--stage", help="stage name for --kind skill (default: cycle through all stages)")
    parser.add_argument("--fault", choices=FAULTS, help="skill demos: the start-state fault (default: random)")
    parser.add_argument("--action-noise", type=float, default=0.0,
                        help="skill demos: std (m) of a DART-style drift added to the executed position target "
                             "while the expert's own action is recorded (default: none)")
    parser.add_argument("--hold-steps", type=int, default=SKILL_HOLD_STEPS,
                        help="skill demos: steps of the expert recorded after its stage is done")
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--cameras", default=",".join(CAMERA_NAMES), help="comma list, or 'none'")
    parser.add_argument("--resolution", type=int, default=DEFAULT_RESOLUTION, help="square image size")
    parser.add_argument("--control-hz", type=int, default=int(DEFAULT_CONTROL_HZ))
    parser.add_argument("--keep-failures", action="store_true", help="also keep unsuccessful demos")
    parser.add_argument("--workers", type=int, default=1, help="processes that run episodes (the same dataset "
                                                               "whatever the number)")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error("--n must be >= 1")
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    if args.action_noise < 0:
        parser.error("--action-noise must be >= 0")
    if args.hold_steps < 0:
        parser.error("--hold-steps must be >= 0")
    if args.action_noise and args.kind != "skill":
        parser.error("--action-noise needs --kind skill")
    if args.stage and args.kind != "skill":
        parser.error("--stage needs --kind skill")
    stages = [s.name for s in TASKS[args.task].stages]
    if args.stage and args.stage not in stages:
        parser.error(f"--stage must be one of {stages}")
    args.cameras = tuple(c for c in args.cameras.split(",") if c and c != "none")
    unknown = set(args.cameras) - set(CAMERA_NAMES)
    if unknown:
        parser.error(f"unknown cameras {sorted(unknown)}; available: {list(CAMERA_NAMES)}")
    return args


Episode = tuple[dict[str, Any], list[dict[str, Any]]]  # (the expert's outcome, the frames it recorded)


def _env(args: argparse.Namespace) -> Env:
    return Env(args.task, control_hz=args.control_hz, cameras=args.cameras, resolution=args.resolution)


def _stage_of(env: Env, args: argparse.Namespace, i: int) -> int:
    """The stage skill demo ``i`` demonstrates: ``--stage``, else the stages in turn."""
    stages = [s.name for s in env.task.stages]
    return stages.index(args.stage) if args.stage else i % len(stages)


def _demo(env: Env, args: argparse.Namespace, i: int) -> Episode:
    """Episode ``i`` of the run: seed ``args.seed + i``, from ``env.reset`` on (nothing carries over)."""
    seed = args.seed + i
    recorded: list[dict[str, Any]] = []

    def record(obs, action, stage_index):
        recorded.append(frame_from(obs, action, stage_index, CONTROL_SOURCE))

    if args.kind == "task":
        return run_task_demo(env, seed, on_frame=record), recorded
    outcome = run_skill_demo(env, _stage_of(env, args, i), seed, fault=args.fault, on_frame=record,
                             action_noise_m=args.action_noise, hold_steps=args.hold_steps)
    return outcome, recorded


_worker: dict[str, Any] = {}  # a worker process's Env and arguments, made once by _start_worker


def _start_worker(args: argparse.Namespace) -> None:
    _worker.update(env=_env(args), args=args)


def _demo_in_worker(i: int) -> Episode:
    return _demo(_worker["env"], _worker["args"], i)


def _episodes(env: Env, args: argparse.Namespace) -> Iterator[Episode]:
    if args.workers == 1:
        for i in range(args.n):
            yield _demo(env, args, i)
        return
    # spawn, never fork: the caller may hold a Zenoh session (skillshot improve does)
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_start_worker, initargs=(args,)) as pool:
        yield from pool.map(_demo_in_worker, range(args.n))


def main(argv: list[str] | None = None) -> int:
    args = _parse(list(sys.argv[1:] if argv is None else argv))
    env = _env(args)
    sink = open_sink(args.out, args.control_hz, build_features(env.task, env.cameras, env.resolution))
    started = time.perf_counter()
    kept = failed = frames = 0
    bar = tqdm(_episodes(env, args), total=args.n, desc=f"{args.task} {args.kind} demos", unit="ep")
    try:
        for i, (outcome, recorded) in enumerate(bar):
            seed = args.seed + i
            if args.kind == "task":
                task_text, kind = env.task.instruction, "demo"
            else:
                task_text, kind = env.task.stages[_stage_of(env, args, i)].description, "skill-demo"
            if not recorded or not (outcome["success"] or args.keep_failures):
                failed += int(not outcome["success"])
                continue
            meta = {"seed": seed, "task_name": args.task, "instruction": env.task.instruction,
                    "stage": outcome.get("stage"), "fault": outcome.get("fault"),
                    "action_noise_m": args.action_noise, "hold_steps": args.hold_steps if args.kind == "skill" else 0,
                    "control_hz": args.control_hz,
                    "cameras": list(env.cameras), "resolution": list(env.resolution), "generator": "sim.demos"}
            sink.begin_episode(task=task_text, kind=kind, meta=meta)
            for frame in recorded:
                sink.add_frame(frame)
            sink.commit_episode(outcome={"success": outcome["success"], "progress": outcome["progress"],
                                         "failure_events": outcome["failure_events"]})
            kept += 1
            failed += int(not outcome["success"])
            frames += len(recorded)
            bar.set_postfix(kept=kept, failed=failed)
    finally:
        bar.close()
        sink.close()
        env.close()
    elapsed = time.perf_counter() - started
    print(f"demos: task={args.task} kind={args.kind} attempted={args.n} succeeded={args.n - failed} "
          f"({100.0 * (args.n - failed) / args.n:.1f}%) kept={kept} frames={frames} "
          f"time={elapsed:.1f}s out={args.out}")
    return 0 if kept else 1


if __name__ == "__main__":
    raise SystemExit(main())
