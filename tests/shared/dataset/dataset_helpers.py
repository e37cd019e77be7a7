"""Shared fixtures-by-function for the dataset tests: a small feature set and synthetic episodes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from shared.dataset import DatasetWriter

H, W = 32, 48
FEATURES: dict[str, dict[str, Any]] = {
    "observation.state": {"dtype": "float32", "shape": [4], "names": ["x", "y", "z", "grip"]},
    "observation.environment_state": {"dtype": "float32", "shape": [3], "names": None},
    "observation.images.front": {"dtype": "video", "shape": [H, W, 3], "names": None},
    "action": {"dtype": "float32", "shape": [7], "names": None},
}


def smooth_image(t: int, seed: int = 0) -> np.ndarray:
    """A smooth, moving gradient: what a renderer produces, friendly to lossy codecs."""
    yy, xx = np.mgrid[0:H, 0:W]
    r = (xx * 4 + t * 3 + seed * 17) % 256
    g = (yy * 6 + t) % 256
    b = np.full_like(xx, (40 + 10 * seed + t) % 256)
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


def noise_image(t: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed * 1000 + t).integers(0, 256, (H, W, 3), dtype=np.uint8)


def make_frame(t: int, seed: int = 0, image=smooth_image, **extra: Any) -> dict[str, Any]:
    base = float(seed * 100 + t)
    return {
        "observation.state": np.array([base, base + 0.5, -base, 0.25], np.float32),
        "observation.environment_state": np.array([seed, t, 1.0], np.float32),
        "observation.images.front": image(t, seed),
        "action": np.arange(7, dtype=np.float32) + base,
        **extra,
    }


def write_episode(writer: DatasetWriter, length: int, seed: int = 0, task: str = "stack the cubes",
                  kind: str = "demo", frame_extra=None, image=smooth_image, **commit: Any) -> int:
    writer.begin_episode(task=task, kind=kind, meta={"seed": seed})
    for t in range(length):
        writer.add_frame(make_frame(t, seed, image, **(frame_extra(t) if frame_extra else {})))
    return writer.commit_episode(outcome={"success": seed % 2 == 0, "progress": 0.5, "failure_events": []},
                                 **commit)


def new_dataset(root: Path, lossless: bool = False, features=None, **kw: Any) -> DatasetWriter:
    return DatasetWriter.create(root, fps=10, features=features or FEATURES, robot_type="floating_gripper",
                                lossless=lossless, **kw)
