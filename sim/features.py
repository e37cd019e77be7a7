"""Dataset feature specs (LeRobot style) for a task and camera configuration.

Frames built by ``frame_from`` match these features; the dataset writer adds its own standard and
extra columns (timestamp, indices, control_source, stage, ...).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.spec import ACTION_DIM, ACTION_NAMES, PROPRIO_DIM, PROPRIO_NAMES
from sim.tasks.base import Task

STATE_KEY = "observation.state"
ENVIRONMENT_KEY = "observation.environment_state"
IMAGE_KEY = "observation.images.{camera}"


def build_features(task: Task, cameras: tuple[str, ...], resolution: tuple[int, int]) -> dict[str, dict[str, Any]]:
    """name -> {"dtype", "shape", "names"}: proprio, object state, one video per camera, action."""
    height, width = resolution
    features: dict[str, dict[str, Any]] = {
        STATE_KEY: {"dtype": "float32", "shape": [PROPRIO_DIM], "names": list(PROPRIO_NAMES)},
        ENVIRONMENT_KEY: {"dtype": "float32", "shape": [task.objects_dim], "names": list(task.objects_names)},
        "action": {"dtype": "float32", "shape": [ACTION_DIM], "names": list(ACTION_NAMES)},
    }
    for camera in cameras:
        features[IMAGE_KEY.format(camera=camera)] = {
            "dtype": "video", "shape": [height, width, 3], "names": ["height", "width", "channels"],
        }
    return features


def frame_from(obs: dict[str, Any], action: np.ndarray, stage: int, control_source: str) -> dict[str, Any]:
    """One dataset frame: the observation an action was chosen from, that action, and who chose it."""
    frame: dict[str, Any] = {
        STATE_KEY: obs["state"]["proprio"],
        ENVIRONMENT_KEY: obs["state"]["objects"],
        "action": np.asarray(action, dtype=np.float32),
        "stage": int(stage),
        "control_source": control_source,
    }
    for camera, image in obs["cameras"].items():
        frame[IMAGE_KEY.format(camera=camera)] = image
    return frame
