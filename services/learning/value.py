"""The value model V(o_t, a_{t:t+H-1}) that decides when to shoot a skill (paper §3.1).

Observation features and encoded action tokens of the proposed chunk condition a flow head over
``[post-chunk proprio (normalised), value * value_scale]``. Predicting where the robot ends up is an
auxiliary target that makes the features about the chunk's consequences; the value coordinate is what the
trigger reads: V is the mean of that coordinate over ``value_samples`` flow samples, and a skill is shot
when V < tau (``value_threshold``, 0 by default, midway between the +-0.5 targets).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from services.learning.base import LearnedModel
from services.learning.config import ValueModelConfig
from services.learning.encoders import mlp
from services.learning.features import (
    ACTION,
    POST_CHUNK_STATE,
    STATE,
    VALUE_TARGET,
    ObservationSpec,
    SpecMismatch,
)
from services.learning.flow import FlowHead


@dataclass(frozen=True)
class ValueEstimate:
    """Scores of a batch of (observation, chunk) pairs."""

    value: np.ndarray  # float32 [B]: mean predicted value
    post_chunk_state: np.ndarray  # float32 [B, P]: mean predicted proprio after the chunk
    trigger: np.ndarray  # bool [B]: value < threshold


class ChunkCritic(ABC):
    """Anything that scores (observation, proposed chunk) pairs: the local model or a network client.

    Contract: observations are the sim's (with ``instruction``), chunks float32 ``[B, horizon, action_dim]``
    as a :class:`~services.learning.policy.ChunkPolicy` returns them; a mismatch with :attr:`spec` raises
    :class:`SpecMismatch` naming the field. ``noise`` (``[B, value_samples, proprio_dim + 1]``) fixes the
    estimate; ``None`` draws it from the implementation's seeded generator.
    """

    @property
    @abstractmethod
    def spec(self) -> ObservationSpec: ...

    @abstractmethod
    def score_batch(self, observations: Sequence[Mapping[str, Any]], chunks: np.ndarray,
                    noise: np.ndarray | None = None) -> ValueEstimate: ...

    def score(self, obs: Mapping[str, Any], chunk: np.ndarray, noise: np.ndarray | None = None) -> ValueEstimate:
        batch_noise = None if noise is None else np.asarray(noise, dtype=np.float32)[None]
        return self.score_batch([obs], np.asarray(chunk, dtype=np.float32)[None], batch_noise)

    def value(self, obs: Mapping[str, Any], chunk: np.ndarray) -> float:
        """V(o, chunk) alone: the shooter's :class:`~services.shooter.interfaces.Critic` (as the value client)."""
        return float(self.score(obs, chunk).value[0])


class ActionChunkEncoder(nn.Module):
    """Per-step action tokens (linear embedding + learned position) flattened through an MLP."""

    def __init__(self, horizon: int, action_dim: int, token_dim: int, hidden_dim: int, out_dim: int):
        super().__init__()
        self.tokens = nn.Linear(action_dim, token_dim)
        self.positions = nn.Parameter(torch.randn(horizon, token_dim) * 0.02)
        self.mix = mlp(horizon * token_dim, hidden_dim, out_dim, num_hidden=1)

    def forward(self, chunk: torch.Tensor) -> torch.Tensor:
        return self.mix((self.tokens(chunk) + self.positions).flatten(1))


class ValueModel(LearnedModel, ChunkCritic):
    kind = "value"
    config_class = ValueModelConfig
    config: ValueModelConfig

    def __init__(self, config: ValueModelConfig):
        super().__init__(config)
        self.chunk_encoder = ActionChunkEncoder(config.horizon, config.action_dim, config.action_token_dim,
                                                config.hidden_dim, config.cond_dim)
        self.joint = nn.Sequential(nn.SiLU(), nn.Linear(2 * config.cond_dim, config.cond_dim))
        self.head = FlowHead(config.proprio_dim + 1, config.cond_dim, config.hidden_dim, config.num_layers,
                             config.time_embed_dim)

    def condition(self, batch: Mapping[str, Any], augment_rng: np.random.Generator | None = None) -> torch.Tensor:
        chunk = self.tensor(batch[ACTION])
        expected = (self.config.horizon, self.config.action_dim)
        if tuple(chunk.shape[1:]) != expected:
            raise SpecMismatch(ACTION, f"chunk shape {tuple(chunk.shape[1:])} != expected {expected}")
        chunk_features = self.chunk_encoder(self.normalizer.normalize(ACTION, chunk))
        return self.joint(torch.cat([self.encode(batch, augment_rng), chunk_features], dim=-1))

    def loss(self, batch: Mapping[str, Any], rng: np.random.Generator) -> torch.Tensor:
        self.require_features(batch, [ACTION, VALUE_TARGET, POST_CHUNK_STATE],
                              " (build value-model windows with value_labels.value_windows)")
        cond = self.condition(batch, augment_rng=rng)
        post_state = self.normalizer.normalize(STATE, self.tensor(batch[POST_CHUNK_STATE]))
        value = self.tensor(batch[VALUE_TARGET]).reshape(-1, 1)
        target = torch.cat([post_state, value * self.config.value_scale], dim=-1)
        return self.head.loss(target, cond, rng, self.config.time_beta_alpha, self.config.time_beta_beta)

    @property
    def noise_shape(self) -> tuple[int, int]:
        """One estimate's initial noise: ``value_samples`` flow samples of the post-chunk proprio and value."""
        return self.config.value_samples, self.config.proprio_dim + 1

    @torch.inference_mode()
    def score_features(self, batch: Mapping[str, Any], noise: np.ndarray | None = None) -> ValueEstimate:
        """Collated features with ``action`` chunks -> estimates; ``noise`` is ``[B, samples, P + 1]``."""
        cond = self.condition(batch)
        batch_size, samples = len(cond), self.config.value_samples
        target_dim = self.config.proprio_dim + 1
        x0 = self.initial_noise(batch_size, (samples, target_dim), noise).view(batch_size * samples, target_dim)
        out = self.head.sample(x0, cond.repeat_interleave(samples, dim=0), self.config.num_inference_steps)
        out = out.view(batch_size, samples, target_dim).mean(1)
        value = (out[:, -1] / self.config.value_scale).cpu().numpy()
        post_state = self.normalizer.unnormalize(STATE, out[:, :-1]).cpu().numpy()
        return ValueEstimate(value=value, post_chunk_state=post_state, trigger=value < self.config.value_threshold)

    def score_batch(self, observations: Sequence[Mapping[str, Any]], chunks: np.ndarray,
                    noise: np.ndarray | None = None) -> ValueEstimate:
        """Sim observations (with ``instruction``) and proposed chunks ``[B, H, A]`` -> estimates."""
        batch = self.observations_to_batch(observations)
        batch[ACTION] = np.asarray(chunks, dtype=np.float32)
        if len(batch[ACTION]) != len(observations):
            raise SpecMismatch(ACTION, f"{len(batch[ACTION])} chunks for {len(observations)} observations")
        return self.score_features(batch, noise)
