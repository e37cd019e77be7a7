"""Dataset features (LeRobot ``{dtype, shape, names}``) and rows, from the sim's recorded Frames."""

from __future__ import annotations

from typing import Any

from shared.messages import Frame


def features_for_frame(frame: Frame) -> dict[str, dict[str, Any]]:
    """The dataset features that hold frames shaped like ``frame`` (state dims, cameras, action)."""
    obs = frame.observation
    features: dict[str, dict[str, Any]] = {
        "observation.state": {"dtype": "float32", "shape": [int(obs.state["proprio"].shape[0])], "names": None},
        "observation.environment_state": {"dtype": "float32", "shape": [int(obs.state["objects"].shape[0])],
                                          "names": None},
        "action": {"dtype": "float32", "shape": [int(frame.action.shape[0])], "names": None},
    }
    for camera, image in sorted(obs.cameras.items()):
        features[f"observation.images.{camera}"] = {"dtype": "video", "shape": list(image.shape),
                                                    "names": ["height", "width", "channels"]}
    return features


def frame_row(frame: Frame, accepted: bool) -> dict[str, Any]:
    """One dataset row from a recorded Frame; ``accepted`` is its repair segment's verdict."""
    obs = frame.observation
    row: dict[str, Any] = {
        "observation.state": obs.state["proprio"],
        "observation.environment_state": obs.state["objects"],
        "action": frame.action,
        "control_source": frame.source,
        "intervention": frame.segment >= 0,
        "segment_index": frame.segment,
        "segment_accepted": bool(accepted and frame.segment >= 0),
        "value": float("nan") if frame.value is None else frame.value,
        "stage": frame.stage,
    }
    for camera, image in obs.cameras.items():
        row[f"observation.images.{camera}"] = image
    return row
