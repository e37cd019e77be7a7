"""Flow-matching action-chunk policies: the task policy and the multi-skill model.

A skill library comes in two layouts with one interface (``skills``, ``for_skill``, ``sample_batch``):

* :class:`SkillModel`: one network conditioned on each skill's text description. Cross-task sharing
  (paper §3.3) is then training on the union of skill datasets, and nearby descriptions ("pick up the
  cube", "pick up the sponge") share weights; one forward pass per batch whatever skills it names.
* :class:`services.learning.skillset.SkillSet`: one such model per skill, the default of ``skillshot
  improve`` because the shared network mixed up skills whose states look alike (its docstring has the
  measurement); a skill that several tasks' demonstrations describe alike trains one member on all of them.

A skill is usable on its own as a :class:`ChunkPolicy` via ``for_skill``, so the shooter drives the task
policy and a skill through the same interface.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, Self

import numpy as np
import torch

from services.learning.base import LearnedModel
from services.learning.config import ModelConfig
from services.learning.features import (
    ACTION,
    ACTION_IS_PAD,
    RELATIVE_ACTION,
    STATE,
    ObservationSpec,
    SpecMismatch,
    to_absolute,
    to_relative,
)
from services.learning.flow import FlowHead

Observation = Mapping[str, Any]


class ChunkPolicy(ABC):
    """Anything that maps an observation to an action chunk: a local model, a bound skill, a network client.

    Contract:

    * ``obs`` is ``{"cameras": {name: uint8[H, W, 3]}, "state": {"proprio": f32[P], "objects": f32[O]},
      "instruction": str}`` (``instruction`` may be fixed by the implementation, as a bound skill does);
      an observation that does not match :attr:`spec` raises :class:`SpecMismatch` naming the field.
    * ``sample`` returns float32 ``[horizon, action_dim]`` absolute actions; execute the first
      ``spec.n_action_steps``.
    * ``noise`` (float32 ``[horizon, action_dim]``, standard normal in normalised action space) fully
      determines the chunk: same observation and noise -> same chunk. ``None`` draws it from the
      implementation's own seeded generator.
    """

    @property
    @abstractmethod
    def spec(self) -> ObservationSpec: ...

    @abstractmethod
    def sample_batch(self, observations: Sequence[Observation], noise: np.ndarray | None = None) -> np.ndarray:
        """float32 ``[B, horizon, action_dim]``; ``noise`` is ``[B, horizon, action_dim]`` or ``None``."""

    @property
    def noise_shape(self) -> tuple[int, int]:
        """One chunk's initial noise: ``[horizon, action_dim]``."""
        return self.spec.horizon, self.spec.action_dim

    def sample(self, obs: Observation, noise: np.ndarray | None = None) -> np.ndarray:
        batch_noise = None if noise is None else np.asarray(noise, dtype=np.float32)[None]
        return self.sample_batch([obs], batch_noise)[0]


class FlowPolicy(LearnedModel, ChunkPolicy):
    """pi0-style policy: observation features condition a flow head over the flattened ``H x A`` chunk."""

    kind = "policy"
    config_class = ModelConfig
    # A task policy keeps absolute world targets: TCP-relative chunks and yaw features measured no gain for it.
    kind_defaults = {"relative_actions": False, "yaw_features": False, "text_norm": "none"}

    def __init__(self, config: ModelConfig):
        super().__init__(config)
        self.head = FlowHead(config.horizon * config.action_dim, config.cond_dim, config.hidden_dim,
                             config.num_layers, config.time_embed_dim)

    # Whether padded chunk steps (past an episode's end: the last action held) are trained on when the config
    # leaves it to the kind (``supervise_padding=None``); see ModelConfig.supervise_padding.
    holds_after_end = False

    @property
    def supervises_padding(self) -> bool:
        choice = self.config.supervise_padding
        return self.holds_after_end if choice is None else choice

    @property
    def chunk_shape(self) -> tuple[int, int]:
        return self.config.horizon, self.config.action_dim

    def loss(self, batch: Mapping[str, Any], rng: np.random.Generator) -> torch.Tensor:
        self.require_features(batch, [ACTION])
        actions = self.tensor(batch[ACTION])
        if tuple(actions.shape[1:]) != self.chunk_shape:
            raise SpecMismatch(ACTION, f"window chunk shape {tuple(actions.shape[1:])} != model's {self.chunk_shape}")
        cond = self.encode(batch, augment_rng=rng)
        if self.config.relative_actions:
            relative = to_relative(actions, self.tensor(batch[STATE]))
            target = self.normalizer.normalize(RELATIVE_ACTION, relative).reshape(len(actions), -1)
        else:
            target = self.normalizer.normalize(ACTION, actions).reshape(len(actions), -1)
        weights = None
        if ACTION_IS_PAD in batch and not self.supervises_padding:
            valid = ~self.tensor(batch[ACTION_IS_PAD], torch.bool)
            weights = valid[:, :, None].expand(-1, -1, self.config.action_dim).reshape(len(actions), -1).float()
        return self.head.loss(target, cond, rng, self.config.time_beta_alpha, self.config.time_beta_beta, weights)

    @torch.inference_mode()
    def sample_features(self, batch: Mapping[str, Any], noise: np.ndarray | None = None) -> np.ndarray:
        """Collated (already checked) features -> float32 ``[B, H, A]`` absolute actions."""
        cond = self.encode(batch)
        x0 = self.initial_noise(len(cond), self.chunk_shape, noise)
        normalized = self.head.sample(x0, cond, self.config.num_inference_steps)
        normalized = normalized.view(len(cond), *self.chunk_shape)
        if self.config.relative_actions:
            relative = self.normalizer.unnormalize(RELATIVE_ACTION, normalized)
            actions = to_absolute(relative, self.tensor(batch[STATE]))
        else:
            actions = self.normalizer.unnormalize(ACTION, normalized)
        if self.config.clip_actions:
            actions = self.normalizer.clip_to_range(ACTION, actions)
        return actions.cpu().numpy()

    def sample_batch(self, observations: Sequence[Observation], noise: np.ndarray | None = None) -> np.ndarray:
        return self.sample_features(self.observations_to_batch(observations), noise)


class SkillModel(FlowPolicy):
    """The skill library: one :class:`FlowPolicy` conditioned on skill descriptions, plus name -> description."""

    kind = "skill"
    # A skill demo ends when its stage is done and the gripper is clear: staying put is what follows.
    holds_after_end = True
    # From perturbed starts TCP-relative chunks, yaw features and standardised descriptions lifted skill
    # success (ModelConfig).
    kind_defaults = {"relative_actions": True, "yaw_features": True, "text_norm": "standardize"}

    def __init__(self, config: ModelConfig, skills: Mapping[str, str] | None = None):
        super().__init__(config)
        self.skills = dict(skills or {})

    def extra_metadata(self) -> dict[str, Any]:
        return {"skills": self.skills}

    @classmethod
    def from_parts(cls, config: ModelConfig, extra: Mapping[str, Any]) -> Self:
        return cls(config, skills=extra.get("skills", {}))

    def update_extra(self, extra: Mapping[str, Any]) -> None:
        unknown = sorted(set(extra) - {"skills"})
        if unknown:
            raise ValueError(f"a skill model's extra metadata has only 'skills', got {unknown}")
        self.skills.update(extra.get("skills", {}))

    def for_skill(self, name: str) -> InstructedPolicy:
        """The named skill as a stand-alone :class:`ChunkPolicy` (its description fixed as the instruction)."""
        if name not in self.skills:
            raise KeyError(f"unknown skill {name!r}; this library has {sorted(self.skills)}")
        return InstructedPolicy(self, self.skills[name])


class SkillLibrary:
    """A skill model or skill set as the shooter's skill library, in this process.

    The interface of :class:`services.shooter.interfaces.SkillLibrary`, as
    :class:`services.serving.clients.SkillLibraryClient` is over the bus: either drives a loop.
    """

    def __init__(self, model: Any):  # SkillModel or skillset.SkillSet
        self.model = model

    def descriptions(self) -> dict[str, str]:
        return dict(self.model.skills)

    def sample(self, skill: str, obs: Observation, noise: np.ndarray | None = None) -> np.ndarray:
        return self.model.for_skill(skill).sample(obs, noise)


class InstructedPolicy(ChunkPolicy):
    """A :class:`ChunkPolicy` with its instruction fixed, whatever ``obs["instruction"]`` says."""

    def __init__(self, policy: ChunkPolicy, instruction: str):
        self.policy = policy
        self.instruction = instruction

    @property
    def spec(self) -> ObservationSpec:
        return self.policy.spec

    def sample_batch(self, observations: Sequence[Observation], noise: np.ndarray | None = None) -> np.ndarray:
        return self.policy.sample_batch([{**obs, "instruction": self.instruction} for obs in observations], noise)
