"""Serves every skill of the library at ``srv/skill/<name>/infer`` (PolicyRequest -> ActionChunk).

The library is one checkpoint: a multi-skill model conditioned on each skill's description, or a
skill set of one model per skill (``services.learning.skillset``); either way a request's instruction
is replaced by the description of the skill whose key it came to, and a batch goes to the model(s) as
one call. ``list`` (at
``srv/skills/<instance>/list``) gives the names and descriptions the judge's prompt shows.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from services.serving.chunks import check_against, observation_dict, request_noise, sample_chunks
from services.serving.server import ChunkServerConfig, ModelService
from shared.messages import ActionChunk, Command, PolicyRequest, Reply
from shared.service import option


@dataclasses.dataclass(frozen=True)
class SkillsConfig(ChunkServerConfig):
    """The skill library."""

    model: str = option("skills", "model name whose announcements trigger a hot reload")


class SkillsService(ModelService):
    role = "skills"
    kind = "skill"
    config: SkillsConfig

    def default_model(self) -> str:
        return "skills"

    def serve_keys(self) -> None:
        self._served: set[str] = set()
        self.bus.serve(self.bus.keys.service_op(self.role, self.config.instance, "list"),
                       lambda _c: Reply(data=self.library()), Command, self.role)
        self._serve_new_skills()

    def _serve_new_skills(self) -> None:
        if self.slot.checkpoint_id is None:
            return
        model, _ = self.slot.get()
        for name in sorted(set(model.skills) - self._served):
            self.bus.serve(self.bus.keys.skill(name), lambda req, n=name: self.infer(n, req), PolicyRequest,
                           f"skill {name}", executor=self.handlers)
            self._served.add(name)

    def _reload(self, path: str) -> None:
        super()._reload(path)
        self._serve_new_skills()  # a new library may bring new skills

    def library(self) -> dict[str, Any]:
        model, checkpoint = self.slot.get()
        return {"skills": dict(model.skills), "checkpoint": checkpoint}

    def infer(self, skill: str, request: PolicyRequest) -> ActionChunk:
        model, current = self.slot.get()
        if skill not in model.skills:
            raise KeyError(f"skill {skill!r} is not in the library ({sorted(model.skills)})")
        obs = observation_dict(request.observation, model.skills[skill])
        check_against(model, obs)
        chunk, checkpoint = self.submit((obs, request_noise(self, request, model, current)))
        return ActionChunk(actions=chunk, source=skill, checkpoint=checkpoint)

    def run_batch(self, items):
        model, checkpoint = self.slot.get()
        return [(chunk, checkpoint) for chunk in sample_chunks(model, list(items))]

    def describe(self) -> dict[str, Any]:
        info = super().describe()
        if self.slot.checkpoint_id is not None:
            info["skills"] = self.library()["skills"]
        return info
