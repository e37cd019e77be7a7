"""Synthetic data and tiny checkpoints for the model-server tests."""

from __future__ import annotations

import numpy as np

PROPRIO, OBJECTS, HORIZON, ACTION_DIM = 9, 6, 16, 7
SKILLS = {"pick_red": "pick up the red cube", "place_red_on_green": "place the red cube on the green cube"}


def synthetic_windows(n: int, seed: int, tasks=("stack the cubes",)):
    from services.learning import ArrayWindows

    rng = np.random.default_rng(seed)
    proprio = rng.uniform(-0.3, 0.3, (n, PROPRIO)).astype(np.float32)
    objects = rng.uniform(-0.3, 0.3, (n, OBJECTS)).astype(np.float32)
    ramp = np.linspace(0, 1, HORIZON, dtype=np.float32)[None, :, None]
    position = proprio[:, None, :3] + ramp * (objects[:, None, :3] - proprio[:, None, :3])
    actions = np.concatenate([position, np.zeros((n, HORIZON, 3), np.float32),
                              np.full((n, HORIZON, 1), 0.04, np.float32)], axis=-1)
    arrays = {"observation.state": proprio, "observation.environment_state": objects, "action": actions,
              "action_is_pad": np.zeros((n, HORIZON), bool), "source": np.zeros(n, np.int64)}
    return ArrayWindows(arrays, [tasks[i % len(tasks)] for i in range(n)])


def train_tiny(tmp, kind, windows, **kwargs):
    from services.learning import ModelConfig, TrainConfig, ValueModelConfig, train

    config_cls = ValueModelConfig if kind == "value" else ModelConfig
    config = config_cls(proprio_dim=PROPRIO, objects_dim=OBJECTS, text_encoder="hashed")
    quick = TrainConfig(steps=20, batch_size=16, warmup_steps=2, progress=False, num_threads=1, log_every=10)
    return train(windows, quick, tmp, kind=kind, model_config=config, **kwargs).checkpoint_path


def observation(seed: int = 0, proprio_dim: int = PROPRIO) -> dict:
    rng = np.random.default_rng(seed)
    return {"cameras": {}, "state": {"proprio": rng.uniform(-0.3, 0.3, proprio_dim).astype(np.float32),
                                     "objects": rng.uniform(-0.3, 0.3, OBJECTS).astype(np.float32)},
            "instruction": "stack the cubes"}
