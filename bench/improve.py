"""Shooting-loop benchmark: ``python bench/improve.py [--modes state,rgb] [--quick-run]``.

In one run, per observation mode (``state``: proprio + object poses; ``rgb``: two 96 x 96 cameras
rendered by the sim, consumed by CNN encoders):

1. a tiny ``skillshot improve`` round on a stack of separate processes (sim, policy, skills,
   value, judge, recorder, trainer, shooter, router) makes small real checkpoints and runs the
   round's shooting rollouts in lock-step through the shooter service: every chunk a policy
   request, a value request, and, when V < tau, judge and skill requests; every frame published
   to the recorder. Its closed-loop control rate (executed actions / wall time of the collect
   request) is the bus rate (targets: >= 200 Hz with state, >= 15 Hz with cameras);
2. the same loop (:class:`ShootingLoop`) in this process on the same checkpoints and seeds, with
   the local objects in place of the bus clients (they are the same interfaces): the in-process
   rate, and bus / in-process as the ratio of what the bus costs;
3. where each side's time goes: wall ms per executed action inside each component's calls
   (``RolloutResult.timings``: policy, critic, skills, judge, robot, audit, events).

``--quick-run`` also times ``skillshot improve --quick`` end to end (target <= 3 min).
Prints a markdown table. The machine is shared: rates are wall time of one run each.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from services.improve.config import ImproveConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

TARGET_HZ = {"state": 200.0, "rgb": 15.0}
QUICK_TARGET_S = 180.0
# one robot: the rate targets are one closed loop's, and the in-process side is one loop
TINY = {"rounds": 1, "demos": 2, "skill_demos": 2, "labelled_rollouts": 3, "eval_episodes": 1,
        "policy_steps": 30, "skill_steps": 30, "value_steps": 30, "finetune_steps": 5, "batch_size": 32,
        "threads": 1, "robots": 1}


def _bus_round(task: str, mode: str, rollouts: int, root: Path) -> tuple[dict, ImproveConfig]:
    """A tiny improve round on a launched stack: (the experiment's state, its config)."""
    from services.improve.cli import RUN_ID, STACK, _stack_args
    from services.improve.config import ImproveConfig
    from services.improve.pipeline import Experiment
    from shared.launcher import launch
    from shared.ports import free_port

    cfg = ImproveConfig(task=task, out=str(root / mode), obs_mode=mode, rollouts=rollouts, **TINY)
    stack, bus = launch(STACK, RUN_ID, port=free_port(), extra_args=_stack_args(cfg), timeout=120,
                        log_dir=cfg.root / "logs")
    try:
        state = Experiment(cfg, bus, say=lambda line: print(f"  [{mode}] {line}", flush=True)).run()
    finally:
        bus.close()
        stack.stop()
    return state, cfg


def local_loop(env, phases: dict, params, emit, policy_path: str | None = None, skills_path: str | None = None,
               robot=None, critic=None, skills=None, policy_noise_scale: float = 1.0):
    """The shooting loop of a run's checkpoints (``state.json`` phases) on ``env``, every component a local
    object in place of its bus client (the same interfaces), the sim-truth judge reading ``env``; the policy
    draws its noise as a one-robot stack's policy server at ``policy_noise_scale`` does.

    ``robot`` (a ``SimRobot`` on ``env``), ``critic`` and ``skills`` replace the run's own where given."""
    import torch

    from services.judge.backends.sim_truth import SimTruthJudge
    from services.learning import SkillLibrary, load_checkpoint
    from services.serving.noise import EpisodeNoise
    from services.shooter.loop import ShootingLoop
    from services.sim.robot import SimRobot

    # as the model servers run (services.serving.server, torch_threads=1); rollouts are chaotic, so another
    # thread count's float rounding would change them
    torch.set_num_threads(1)
    robot = robot or SimRobot("r0", env)
    policy = EpisodeNoise(load_checkpoint(policy_path or phases["policy0"]["path"], kind="policy"), policy_noise_scale)
    return ShootingLoop(robot, policy,
                        critic or load_checkpoint(phases["value"]["path"], kind="value"),
                        skills or SkillLibrary(load_checkpoint(skills_path or phases["skills"]["path"], kind="skill")),
                        SimTruthJudge(lambda _robot_id: robot.state()), params, emit,
                        env.task.instruction, [s.name for s in env.task.stages])


def _in_process_rate(task: str, mode: str, state: dict, cfg: ImproveConfig) -> tuple[float, dict[str, float]]:
    """The round's rollouts again, every component a local object: (executed actions per second, timings)."""
    from services.shooter.loop import total_timings
    from sim.env import Env

    env = Env(task, cameras=() if mode == "state" else ("front", "wrist"))
    loop = local_loop(env, state["phases"], cfg.shooting(), lambda *event: None,
                      policy_noise_scale=cfg.n_policy_noise_scale)
    steps, summaries, started = 0, [], time.monotonic()
    try:
        for seed in cfg.seeds("collect", cfg.n_rollouts, 0):
            result = loop.run(seed)
            steps += result.steps
            summaries.append(result.summary())
    finally:
        env.close()
    return steps / (time.monotonic() - started), total_timings(summaries)


def _quick_run(task: str, root: Path) -> float:
    started = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "shared.cli", "improve", "--quick", "--task", task,
                          "--out", str(root / "quick")], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"skillshot improve --quick failed:\n{out.stderr[-2000:]}")
    return time.monotonic() - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="drawer")
    parser.add_argument("--modes", default="state,rgb", help="observation modes, comma-separated")
    parser.add_argument("--rollouts", type=int, default=3, help="shooting rollouts per mode")
    parser.add_argument("--quick-run", action="store_true", help="also time `skillshot improve --quick`")
    args = parser.parse_args(argv)
    from services.shooter.loop import TIMED_COMPONENTS as COMPONENTS
    from services.shooter.loop import total_timings

    rows, breakdown = [], []
    with tempfile.TemporaryDirectory(prefix="bench-improve-") as tmp:
        for mode in [m for m in args.modes.split(",") if m]:
            print(f"{mode}: tiny improve round on a stack of processes ...", flush=True)
            state, cfg = _bus_round(args.task, mode, args.rollouts, Path(tmp))
            collect = state["rounds"][0]["collect"]
            steps = sum(r["steps"] for r in collect["rollouts"])
            print(f"{mode}: the same rollouts in this process ...", flush=True)
            local_hz, local_timings = _in_process_rate(args.task, mode, state, cfg)
            rows.append((mode, steps, collect["control_hz"], local_hz))
            breakdown.append((mode, steps, collect["wall_s"], total_timings(collect["rollouts"]), local_hz,
                              local_timings))
        quick_s = _quick_run(args.task, Path(tmp)) if args.quick_run else None
    print(f"\n## Shooting loop, lock-step, {args.task} ({args.rollouts} rollouts per mode)\n")
    print("| observations | steps | bus (all services separate processes) | in-process | bus / in-process | target |")
    print("|---|---|---|---|---|---|")
    for mode, steps, bus_hz, local_hz in rows:
        target = TARGET_HZ.get(mode, TARGET_HZ["rgb"])
        mark = "ok" if bus_hz >= target else "MISSED"
        print(f"| {mode} | {steps} | {bus_hz:.0f} Hz | {local_hz:.0f} Hz | {bus_hz / local_hz:.2f} "
              f"| >= {target:.0f} Hz ({mark}) |")
    print("\n### Where a step's time goes (ms per executed action: bus / in-process; the critic's checks of skill "
          "chunks overlap the robot's execution, so parts can add up to more than the total)\n")
    print("| observations | " + " | ".join(COMPONENTS) + " | total |")
    print("|---" * (len(COMPONENTS) + 2) + "|")
    for mode, steps, wall_s, bus, local_hz, local in breakdown:
        cells = [f"{1e3 * bus[c] / steps:.2f} / {1e3 * local[c] / steps:.2f}" for c in COMPONENTS]
        print(f"| {mode} | " + " | ".join(cells) + f" | {1e3 * wall_s / steps:.2f} / {1e3 / local_hz:.2f} |")
    if quick_s is not None:
        mark = "ok" if quick_s <= QUICK_TARGET_S else "MISSED"
        print(f"\n`skillshot improve --quick --task {args.task}`: {quick_s / 60:.1f} min "
              f"(target <= {QUICK_TARGET_S / 60:.0f} min, {mark})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
