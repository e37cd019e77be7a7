"""Turning bus requests into model batches and back (shared by the policy and skills servers)."""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.errors import WireError
from shared.messages import Observation, PolicyRequest


def observation_dict(obs: Observation, instruction: str) -> dict[str, Any]:
    """The dict the learning models take, from a wire Observation."""
    return {"cameras": obs.cameras, "state": obs.state, "instruction": instruction}


def check_against(model: Any, obs: dict[str, Any]) -> None:
    """Raise SpecMismatch (naming the field) if ``obs`` does not fit what ``model`` reads."""
    from services.learning import observation_to_features

    model.spec.check_features(observation_to_features(obs))


def request_noise(service: Any, request: PolicyRequest, model: Any, checkpoint: str) -> np.ndarray:
    """The request's own noise, checked against ``model``'s shape (a bad one would fail its whole batch),
    or its episode's next draw at the server's ``noise_scale`` (:meth:`services.serving.server.ModelService.noise`)."""
    if request.noise is None:
        return service.noise(request.observation, model, checkpoint, service.config.noise_scale)
    if tuple(request.noise.shape) != tuple(model.noise_shape):
        raise WireError(f"shape {tuple(request.noise.shape)} != the model's {tuple(model.noise_shape)}", "noise")
    return request.noise


def sample_chunks(model: Any, items: list[tuple[dict[str, Any], np.ndarray]]) -> list[np.ndarray]:
    """One forward pass over (observation, noise) items."""
    chunks = model.sample_batch([obs for obs, _ in items], np.stack([noise for _, noise in items]))
    return [np.asarray(chunk, np.float32) for chunk in chunks]
