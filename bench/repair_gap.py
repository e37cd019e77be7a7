"""Skill repairs from the task policy's own failure states, against the scripted expert from the same states.

``python bench/repair_gap.py RUN_DIR [--rollouts 12] [--policy CHECKPOINT] [--skills CHECKPOINT]``

``RUN_DIR`` is the output of a ``skillshot improve`` run (its ``state.json`` names the checkpoints).
The shooting loop runs in this process (sim-truth judge, the run's policy, skill library and frozen value
model, the run's shooter parameters). At every skill trial the sim is snapshotted and the stage's scripted
expert is given the same state and the same M actions; then the snapshot is restored and the trial goes
on as it would. Per skill, the table shows how often the learned skill repaired its stage (the judge
accepted), how often its stage held at any moment of the trial (a repair undone before the judge looked
shows as reached but not accepted), how often the expert repaired it from the very same states, and how many
actions the skill ran before the judge was asked (M = 100 when the value model never gave c consecutive
non-negative checks).

A large gap says the skills, not the loop or the judge, limit what the loop can retain: the states the
policy fails in are outside what the skills learned from their perturbed starts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")


def expert_repairs(env, stage: int, budget: int) -> bool:
    """Whether the stage's expert achieves ``stage`` from the current state within ``budget`` actions."""
    from sim.experts.compose import make_stage_expert

    expert = make_stage_expert(env.task, stage, np.random.default_rng(0))
    for _ in range(budget):
        env.step(np.clip(expert.act(), env.action_space.low, env.action_space.high))
        if env.monitor.predicates[stage]:
            return True
    return False


def main(argv: list[str] | None = None) -> int:
    from tqdm import tqdm

    from bench.improve import local_loop
    from services.improve.config import SEED_BASE, ImproveConfig
    from services.shooter.loop import ShootingParams
    from sim.env import Env

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--rollouts", type=int, default=12)
    parser.add_argument("--policy", help="policy checkpoint (default: the run's initial policy)")
    parser.add_argument("--skills", help="skill-library checkpoint (default: the run's)")
    args = parser.parse_args(argv)
    state = json.loads((args.run_dir / "state.json").read_text())
    phases = state["phases"]
    task = _task_from_data(phases["demos"]["path"])
    env = Env(task, cameras=())
    # the run's own loop (its verify_every and policy_exec); a run directory without its config: the paper's
    params = (ImproveConfig.from_recorded(state["config"]).shooting() if "config" in state
              else ShootingParams(consecutive_ok=env.task.shooter_consecutive_ok, audit=True))
    trials: dict[str, list[tuple[bool, bool, bool, int]]] = defaultdict(list)
    pending: dict[str, object] = {"stage": None}
    step_env = env.step

    def step_and_watch(action):
        out = step_env(action)
        if pending["stage"] is not None and env.monitor.predicates[pending["stage"]]:
            pending["reached"] = True
        return out

    env.step = step_and_watch

    def on_event(kind: str, _episode: int, step: int, data: dict) -> None:
        if kind == "skill_start":
            snapshot = env.snapshot()
            pending.update(expert=expert_repairs(env, data["stage"], params.max_skill_actions), step=step)
            env.restore(snapshot)
            pending.update(stage=data["stage"], reached=False)  # watched from here: the skill's own steps
        elif kind == "verify":
            trials[data["skill"]].append((bool(data["accepted"]), bool(pending["reached"]), bool(pending["expert"]),
                                          step - int(pending["step"])))
            pending["stage"] = None

    noise_scale = ImproveConfig.from_recorded(state.get("config", {})).n_policy_noise_scale
    loop = local_loop(env, phases, params, on_event, policy_path=args.policy, skills_path=args.skills,
                      policy_noise_scale=noise_scale)
    statuses: dict[str, int] = defaultdict(int)
    first = SEED_BASE["collect"]  # round 0's collection seeds
    for seed in tqdm(range(first, first + args.rollouts), desc=f"{task} shooting rollouts", unit="ep"):
        statuses[loop.run(seed).status] += 1
    env.close()
    print(f"\n## Skill repairs from the policy's own states vs the expert from the same states ({task}, "
          f"{args.rollouts} shooting rollouts: " + ", ".join(f"{n} {s}" for s, n in sorted(statuses.items())) + ")\n")
    print("| skill | trials | skill repaired | stage reached in the trial | expert repaired (same states) | "
          "actions before verify (median) |")
    print("|---|---:|---:|---:|---:|---:|")
    for skill, rows in trials.items():
        ok, reached, expert, actions = (np.array(column) for column in zip(*rows, strict=True))
        print(f"| {skill} | {len(rows)} | {ok.mean():.2f} | {reached.mean():.2f} | {expert.mean():.2f} | "
              f"{int(np.median(actions))} |")
    return 0


def _task_from_data(dataset: str) -> str:
    """The sim task a run's expert demos D_0 were recorded on."""
    from shared.dataset import DatasetReader

    return DatasetReader(dataset).episodes[0]["meta"]["task_name"]


if __name__ == "__main__":
    sys.exit(main())
