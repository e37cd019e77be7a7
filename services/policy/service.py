"""Serves ``PolicyRequest -> ActionChunk`` at ``srv/policy/<task>/infer``, batched, hot-reloaded."""

from __future__ import annotations

import dataclasses

from services.serving.chunks import check_against, observation_dict, request_noise, sample_chunks
from services.serving.server import ChunkServerConfig, ModelService
from shared.keys import check_segment
from shared.messages import ActionChunk, PolicyRequest
from shared.service import option


@dataclasses.dataclass(frozen=True)
class PolicyConfig(ChunkServerConfig):
    """The task policy of one task."""

    task: str = option("stack3", "task whose policy this serves (names the key srv/policy/<task>/infer)")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_segment(self.task, "task")


class PolicyService(ModelService):
    role = "policy"
    kind = "policy"
    config: PolicyConfig

    def default_model(self) -> str:
        return f"policy/{self.config.task}"

    def serve_keys(self) -> None:
        self.bus.serve(self.bus.keys.policy(self.config.task), self.infer, PolicyRequest, self.role,
                       executor=self.handlers)

    def infer(self, request: PolicyRequest) -> ActionChunk:
        obs = observation_dict(request.observation, request.instruction)
        model, current = self.slot.get()
        check_against(model, obs)
        chunk, checkpoint = self.submit((obs, request_noise(self, request, model, current)))
        return ActionChunk(actions=chunk, source="policy", checkpoint=checkpoint)

    def run_batch(self, items):
        model, checkpoint = self.slot.get()
        return [(chunk, checkpoint) for chunk in sample_chunks(model, list(items))]
