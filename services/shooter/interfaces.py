"""What the shooting loop talks to. Local models and bus clients both satisfy these.

Observations are the dicts the learning models take:
``{"cameras": {name: uint8[H, W, 3]}, "state": {"proprio": f32[P], "objects": f32[O]},
"instruction": str}``, plus ``robot_id`` / ``step`` / ``episode`` / ``seed`` for the servers
(:func:`model_observation`).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from shared.messages import JudgeRequest, JudgeVerdict, Observation


def model_observation(obs: Observation, instruction: str) -> dict[str, Any]:
    """What the loop hands its models for one sim observation. The robot, its episode and the episode's seed
    travel with it: a model server draws a request's noise from a stream of that episode
    (services/serving/noise.py), so neither the robots beside it nor the episodes before it change its chunks."""
    return {"cameras": obs.cameras, "state": obs.state, "instruction": instruction, "robot_id": obs.robot_id,
            "step": obs.step, "episode": obs.episode, "seed": obs.seed}


class ChunkSource(Protocol):
    """The task policy: observation -> float32 [H, A] chunk (execute the first n)."""

    def sample(self, obs: dict[str, Any], noise: np.ndarray | None = None) -> np.ndarray: ...


class Critic(Protocol):
    """The value model: V(o_t, a_{t:t+H-1}); a trial is triggered when it is below tau."""

    def value(self, obs: dict[str, Any], chunk: np.ndarray) -> float: ...


class SkillLibrary(Protocol):
    """Skills by name, each a chunk source conditioned on its own description."""

    def descriptions(self) -> dict[str, str]: ...

    def sample(self, skill: str, obs: dict[str, Any]) -> np.ndarray: ...


class Judge(Protocol):
    """Select / verify / complete (see services.judge)."""

    def ask(self, request: JudgeRequest) -> JudgeVerdict: ...
