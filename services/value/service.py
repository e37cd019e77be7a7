"""Serves ``ValueRequest -> ValueScore`` at ``srv/value/<task>/score``, batched, hot-reloaded."""

from __future__ import annotations

import dataclasses

import numpy as np

from services.serving.chunks import check_against, observation_dict
from services.serving.server import ModelServerConfig, ModelService
from shared.keys import check_segment
from shared.messages import ValueRequest, ValueScore
from shared.service import option


@dataclasses.dataclass(frozen=True)
class ValueConfig(ModelServerConfig):
    """The value model of one task (frozen after its initial training, per the paper)."""

    task: str = option("stack3", "task whose value model this serves (names the key srv/value/<task>/score)")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_segment(self.task, "task")


class ValueService(ModelService):
    role = "value"
    kind = "value"
    config: ValueConfig

    def default_model(self) -> str:
        return f"value/{self.config.task}"

    def serve_keys(self) -> None:
        self.bus.serve(self.bus.keys.value(self.config.task), self.score, ValueRequest, self.role,
                       executor=self.handlers)

    def score(self, request: ValueRequest) -> ValueScore:
        obs = observation_dict(request.observation, request.instruction)
        model, current = self.slot.get()
        check_against(model, obs)
        expected = (model.spec.horizon, model.spec.action_dim)
        if request.actions.shape != expected:
            raise ValueError(f"actions: shape {request.actions.shape} != expected {expected}")
        noise = self.noise(request.observation, model, current)
        value, post_state, checkpoint = self.submit((obs, request.actions, noise))
        return ValueScore(value=value, predicted_state=post_state, checkpoint=checkpoint)

    def run_batch(self, items):
        model, checkpoint = self.slot.get()
        estimate = model.score_batch([obs for obs, _, _ in items], np.stack([chunk for _, chunk, _ in items]),
                                     np.stack([noise for _, _, noise in items]))
        return [(float(v), np.asarray(s, np.float32), checkpoint)
                for v, s in zip(estimate.value, estimate.post_chunk_state, strict=True)]
