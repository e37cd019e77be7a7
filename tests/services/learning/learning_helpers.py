"""Synthetic windows in the dataset reader's format, small enough to train on in seconds."""

from __future__ import annotations

import numpy as np

from services.learning.features import (
    ACTION,
    ACTION_IS_PAD,
    OBJECTS,
    SOURCE,
    STATE,
    ArrayWindows,
    image_key,
)

PROPRIO, OBJECTS_DIM, HORIZON, ACTION_DIM = 9, 6, 16, 7
TASKS = ("stack the red cube on the blue cube", "open the drawer")


def expert_chunk(proprio: np.ndarray, objects: np.ndarray, task_index: np.ndarray) -> np.ndarray:
    """A deterministic 'expert': the chunk moves from the EE toward an object, task-dependent target."""
    target = np.where(task_index[:, None] == 0, objects[:, :3], objects[:, 3:6])
    ramp = np.linspace(0.0, 1.0, HORIZON, dtype=np.float32)[None, :, None]
    position = proprio[:, None, :3] + ramp * (target - proprio[:, :3])[:, None, :]
    rotation = np.zeros((len(proprio), HORIZON, 3), dtype=np.float32)
    width = np.where(task_index[:, None, None] == 0, 0.02, 0.07) * np.ones((1, HORIZON, 1))
    return np.concatenate([position, rotation, width], axis=-1).astype(np.float32)


def make_windows(n: int, seed: int = 0, images: bool = False, image_size: int = 96, pad_last: int = 0,
                 source: int = 0) -> ArrayWindows:
    rng = np.random.default_rng(seed)
    proprio = rng.uniform(-0.3, 0.3, (n, PROPRIO)).astype(np.float32)
    objects = rng.uniform(-0.3, 0.3, (n, OBJECTS_DIM)).astype(np.float32)
    task_index = rng.integers(0, len(TASKS), n)
    arrays = {STATE: proprio, OBJECTS: objects, ACTION: expert_chunk(proprio, objects, task_index)}
    is_pad = np.zeros((n, HORIZON), dtype=bool)
    if pad_last:
        is_pad[:, HORIZON - pad_last:] = True
    arrays[ACTION_IS_PAD] = is_pad
    arrays[SOURCE] = np.full(n, source, dtype=np.int64)
    if images:
        for camera in ("front", "wrist"):
            arrays[image_key(camera)] = rng.integers(0, 256, (n, image_size, image_size, 3), dtype=np.uint8)
    return ArrayWindows(arrays, [TASKS[i] for i in task_index])


def observation_of(windows: ArrayWindows, index: int) -> dict:
    """The sim-format observation a window was made from."""
    window = windows[index]
    cameras = {key.rsplit(".", 1)[1]: value for key, value in window.items() if key.startswith("observation.images.")}
    return {"cameras": cameras, "state": {"proprio": window[STATE], "objects": window[OBJECTS]},
            "instruction": window["task"]}


def small_config(**overrides):
    """A state-mode policy config on the synthetic data, with the offline hashed text encoder."""
    from services.learning.config import ModelConfig

    return ModelConfig(**{"proprio_dim": PROPRIO, "objects_dim": OBJECTS_DIM, "text_encoder": "hashed", **overrides})


def quick_train_config(**overrides):
    from services.learning.config import TrainConfig

    values = {"steps": 30, "batch_size": 32, "lr": 2e-3, "warmup_steps": 5, "progress": False, "num_threads": 1,
              "log_every": 10, **overrides}
    return TrainConfig(**values)
