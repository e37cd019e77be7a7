"""The initial data of an experiment, made in-process from the sim and its scripted experts.

* D_0: full-task expert demonstrations (``skillshot demos``).
* Skill demonstrations: per stage, from perturbed and failure starts, recorded under the
  stage's description (the skill library's conditioning text).
* Labelled rollouts: the initial task policy run alone, each episode labelled with the sim's
  ground-truth failure events — the value model's training data (and its held-out audit set).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shared.dataset import DatasetWriter
from sim import demos
from sim.env import Env
from sim.features import build_features, frame_from
from sim.registry import TASKS

N_EXEC = 8


def _exists(path: Path) -> bool:
    return (path / "meta" / "info.json").exists()


def _camera_flag(cameras: tuple[str, ...]) -> str:
    return ",".join(cameras) if cameras else "none"


def _fresh(out: Path) -> None:
    """These run only while their phase is unfinished: what an interrupted run left is made again."""
    if out.exists():
        shutil.rmtree(out)


def expert_demos(task: str, out: Path, n: int, seed: int, cameras: tuple[str, ...]) -> Path:
    _fresh(out)
    code = demos.main(["--task", task, "--n", str(n), "--out", str(out), "--seed", str(seed),
                       "--cameras", _camera_flag(cameras)])
    if code:
        raise RuntimeError(f"expert demos for {task} produced no episode")
    return out


def skill_demos(task: str, out: Path, per_stage: int, seed: int, cameras: tuple[str, ...]) -> dict[str, str]:
    """Skill demos of every stage into one dataset; returns the library (stage name -> description)."""
    stages = TASKS[task].stages
    _fresh(out)
    for i, stage in enumerate(stages):
        demos.main(["--task", task, "--kind", "skill", "--stage", stage.name, "--n", str(per_stage),
                    "--out", str(out), "--seed", str(seed + i * per_stage), "--cameras", _camera_flag(cameras)])
    return {stage.name: stage.description for stage in stages}


def labelled_rollouts(task: str, policy_path: str, out: Path, seeds: list[int], cameras: tuple[str, ...]) -> Path:
    """Roll the policy out alone; keep every episode with its ground-truth failure events."""
    _fresh(out)
    from services.learning import load_checkpoint

    policy = load_checkpoint(policy_path, kind="policy")
    env = Env(task, cameras=cameras)
    writer = DatasetWriter.create(out, fps=int(round(1 / env.control_dt)),
                                  features=build_features(env.task, env.cameras, env.resolution))
    failures = 0
    try:
        for seed in tqdm(seeds, desc="labelled policy rollouts", unit="ep"):
            obs, _ = env.reset(seed=seed)
            writer.begin_episode(task=env.task.instruction, kind="eval",
                                 meta={"seed": seed, "purpose": "value-labels", "policy": policy.checkpoint_id})
            done = False
            while not done:
                chunk = policy.sample({**obs, "instruction": env.task.instruction})
                for action in np.asarray(chunk, np.float32)[:N_EXEC]:
                    writer.add_frame(frame_from(obs, action, env.monitor.stage_index, "policy"))
                    obs, _, terminated, truncated, _ = env.step(action)
                    done = terminated or truncated
                    if done:
                        break
            truth = env.privileged_state()
            failures += int(bool(truth["failure_events"]))
            writer.commit_episode(outcome={"success": truth["success"], "progress": truth["progress"],
                                           "failure_events": truth["failure_events"]})
    finally:
        writer.close()
        env.close()
    print(f"labelled rollouts: {len(seeds)} episodes, {failures} with failures, out={out}")
    return out
