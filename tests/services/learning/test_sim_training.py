"""A real signal (slow, ``pytest -m slow``): a state policy trained on scripted Drawer demos succeeds in sim.

Measured here (50 demos, 3,000 x 256 steps, 20 evaluation rollouts on unseen seeds, execute 8 of 16):
Drawer 4-6 / 20 successes, mean progress ~0.5; Stack-3 0-1 / 20 (progress ~0.15), which is why this test
uses Drawer. Evaluation seeds are disjoint from demonstration seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.learning import ArrayWindows, ModelConfig, TrainConfig, train

pytestmark = pytest.mark.slow
EVAL_SEEDS = range(10_000, 10_020)


def _demo_windows(env, seeds) -> ArrayWindows:
    from sim.experts.rollout import run_task_demo

    parts = []
    for seed in seeds:
        frames = []
        run_task_demo(env, seed, lambda obs, action, stage, frames=frames: frames.append((obs["state"], action)))
        episode = {"observation.state": np.stack([s["proprio"] for s, _ in frames]),
                   "observation.environment_state": np.stack([s["objects"] for s, _ in frames]),
                   "action": np.stack([a for _, a in frames])}
        parts.append(ArrayWindows.from_episode(episode, env.task.instruction, horizon=16))
    return ArrayWindows.concatenate(parts)


def test_drawer_policy_from_50_demos_succeeds_sometimes(tmp_path):
    sim_env = pytest.importorskip("sim.env")
    env = sim_env.Env("drawer", cameras=())
    windows = _demo_windows(env, range(50))
    config = ModelConfig(proprio_dim=windows.arrays["observation.state"].shape[1],
                         objects_dim=windows.arrays["observation.environment_state"].shape[1])
    policy = train(windows, TrainConfig(steps=3000, batch_size=256, progress=False), tmp_path,
                   model_config=config).model
    successes = 0
    for seed in EVAL_SEEDS:
        obs, _ = env.reset(seed=seed)
        done = False
        while not done and env.step_count < env.max_steps:
            chunk = policy.sample({**obs, "instruction": env.task.instruction})
            for action in chunk[: config.n_action_steps]:
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    done = True
                    break
        successes += bool(env.privileged_state()["success"])
    assert successes >= 1, f"0 / {len(EVAL_SEEDS)} successes"
