"""Turning bus requests into model batches and back (shared by the policy and skills servers)."""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.messages import Observation


def observation_dict(obs: Observation, instruction: str) -> dict[str, Any]:
    """The dict the learning models take, from a wire Observation."""
    return {"cameras": obs.cameras, "state": obs.state, "instruction": instruction}


def check_against(model: Any, obs: dict[str, Any]) -> None:
    """Raise SpecMismatch (naming the field) if ``obs`` does not fit what ``model`` reads."""
    from services.learning import observation_to_features

    model.spec.check_features(observation_to_features(obs))


def sample_chunks(model: Any, items: list[tuple[dict[str, Any], np.ndarray | None]]) -> list[np.ndarray]:
    """One forward pass per noise kind: requests that bring their own noise (DSRL) and those that do not."""
    out: list[np.ndarray | None] = [None] * len(items)
    with_noise = [i for i, (_, noise) in enumerate(items) if noise is not None]
    without = [i for i, (_, noise) in enumerate(items) if noise is None]
    if with_noise:
        chunks = model.sample_batch([items[i][0] for i in with_noise], np.stack([items[i][1] for i in with_noise]))
        for i, chunk in zip(with_noise, chunks, strict=True):
            out[i] = chunk
    if without:
        chunks = model.sample_batch([items[i][0] for i in without], None)
        for i, chunk in zip(without, chunks, strict=True):
            out[i] = chunk
    return [np.asarray(c, np.float32) for c in out]
