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
from sim.experts.rollout import SKILL_HOLD_STEPS
from sim.features import build_features, frame_from
from sim.registry import TASKS

# A policy that neither fails visibly nor advances a stage for this long has failed too (it wanders or
# dithers): the value model must learn to flag that, so such episodes get a ground-truth "no progress"
# failure. Longer than any skill needs for its stage (< 6 s in the expert demos).
NO_PROGRESS_S = 8.0
# Entropy tag of the labelled rollouts' noise generator (beside the policy's noise seed) at a noise scale below 1.
LABELLED_NOISE_STREAM = 7


# Fewer episodes than this per extra process run faster in one: spawning a worker (imports, Env) takes
# ~2 s, an expert episode ~0.1-0.3 s.
EPISODES_PER_WORKER = 20


def _workers(episodes: int, workers: int) -> int:
    return max(1, min(workers, episodes // EPISODES_PER_WORKER))


def _exists(path: Path) -> bool:
    return (path / "meta" / "info.json").exists()


def _camera_flag(cameras: tuple[str, ...]) -> str:
    return ",".join(cameras) if cameras else "none"


def _fresh(out: Path) -> None:
    """These run only while their phase is unfinished: what an interrupted run left is made again."""
    if out.exists():
        shutil.rmtree(out)


def expert_demos(task: str, out: Path, n: int, seed: int, cameras: tuple[str, ...], workers: int = 1) -> Path:
    _fresh(out)
    code = demos.main(["--task", task, "--n", str(n), "--out", str(out), "--seed", str(seed),
                       "--cameras", _camera_flag(cameras), "--workers", str(_workers(n, workers))])
    if code:
        raise RuntimeError(f"expert demos for {task} produced no episode")
    return out


def skill_demos(task: str, out: Path, per_stage: int, seed: int, cameras: tuple[str, ...],
                action_noise_m: float = 0.0, hold_steps: int = SKILL_HOLD_STEPS, workers: int = 1) -> dict[str, str]:
    """Skill demos of every stage into one dataset (``per_stage`` attempted, failed ones dropped, each
    optionally disturbed: ``sim.experts.rollout.run_skill_demo``; ``workers`` processes run them);
    returns the library (stage name -> description)."""
    stages = TASKS[task].stages
    _fresh(out)
    for i, stage in enumerate(stages):
        demos.main(["--task", task, "--kind", "skill", "--stage", stage.name, "--n", str(per_stage),
                    "--out", str(out), "--seed", str(seed + i * per_stage), "--cameras", _camera_flag(cameras),
                    "--action-noise", str(action_noise_m), "--hold-steps", str(hold_steps),
                    "--workers", str(_workers(per_stage, workers))])
    return {stage.name: stage.description for stage in stages}


def labelled_rollouts(task: str, policy_path: str, out: Path, seeds: list[int], cameras: tuple[str, ...],
                      n_exec: int, noise_scale: float = 1.0) -> Path:
    """Roll the policy out alone (``n_exec`` actions of each chunk, its initial noise at std ``noise_scale``, as
    the loop runs it); keep every episode with its ground-truth failure events."""
    _fresh(out)
    from services.learning import load_checkpoint
    from services.serving.noise import scaled

    policy = load_checkpoint(policy_path, kind="policy")
    draws = np.random.default_rng([policy.config.noise_seed, LABELLED_NOISE_STREAM])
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
            stage, stage_since, stuck = env.monitor.stage_index, 0, []
            while not done:
                # at std 1 the model's own draws, as before the setting existed
                noise = (None if noise_scale == 1.0 else
                         scaled(draws.standard_normal(policy.noise_shape, dtype=np.float32), noise_scale))
                chunk = policy.sample({**obs, "instruction": env.task.instruction}, noise)
                for action in np.asarray(chunk, np.float32)[:n_exec]:
                    writer.add_frame(frame_from(obs, action, env.monitor.stage_index, "policy"))
                    obs, _, terminated, truncated, _ = env.step(action)
                    done = terminated or truncated
                    if env.monitor.stage_index != stage:
                        stage, stage_since = env.monitor.stage_index, env.step_count
                    elif (env.step_count - stage_since) * env.control_dt >= NO_PROGRESS_S and not done:
                        stuck.append({"kind": "no_progress", "step": env.step_count,
                                      "detail": f"stage {stage} not completed for {NO_PROGRESS_S:.0f} s"})
                        stage_since = env.step_count  # report again only after another full period
                    if done:
                        break
            truth = env.privileged_state()
            events = sorted(truth["failure_events"] + stuck, key=lambda e: e["step"])
            failures += int(bool(events))
            writer.commit_episode(outcome={"success": truth["success"], "progress": truth["progress"],
                                           "failure_events": events})
    finally:
        writer.close()
        env.close()
    print(f"labelled rollouts: {len(seeds)} episodes, {failures} with failures, out={out}")
    return out
