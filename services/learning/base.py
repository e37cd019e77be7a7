"""What every learned model here shares: normalisation, text table, observation encoder, provenance.

A :class:`LearnedModel` is the unit the trainer optimises and a checkpoint stores. Subclasses add a head
and say how a training batch becomes a loss; everything from raw features to the conditioning vector is
done once, here, for training and inference alike.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Self

import numpy as np
import torch
from torch import nn

from services.learning.config import ModelConfig
from services.learning.encoders import ObservationEncoder, derived_state_features
from services.learning.features import (
    ACTION,
    OBJECTS,
    RELATIVE_ACTION,
    STATE,
    TASK,
    ObservationSpec,
    SpecMismatch,
    collate,
    image_key,
    observation_to_features,
)
from services.learning.normalize import Normalizer, Stats
from services.learning.text import TextStandardizer, TextTable


class LearnedModel(nn.Module, ABC):
    """Contract for subclasses: set ``kind`` (the checkpoint's model kind) and ``config_class``; implement
    :meth:`loss` on a collated numpy batch of windows. Randomness comes only from the ``rng`` argument, so a
    training run is reproducible from its seed."""

    kind: ClassVar[str]
    config_class: ClassVar[type[ModelConfig]] = ModelConfig
    # What this kind makes of config fields left at None (e.g. ``relative_actions``); fixed in ``self.config``.
    kind_defaults: ClassVar[dict[str, Any]] = {}

    def __init__(self, config: ModelConfig):
        super().__init__()
        if not isinstance(config, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, got {type(config).__name__}")
        self.config = config = self.resolve_config(config)
        dims = {STATE: config.proprio_dim, ACTION: config.action_dim}
        if config.uses_object_state:
            dims[OBJECTS] = config.objects_dim
        if config.relative_actions:  # absolute stats still bound the returned actions
            dims[RELATIVE_ACTION] = config.action_dim
        self.normalizer = Normalizer(dims, modes={ACTION: config.action_norm, RELATIVE_ACTION: config.action_norm})
        self.obs_encoder = ObservationEncoder(config)
        self.text_table = TextTable(config.text_encoder, config.text_dim)
        self.text_standardizer = TextStandardizer(config.text_dim) if config.text_norm == "standardize" else None
        # Provenance, filled in by save/load: which checkpoint these weights are, and which they came from.
        self.checkpoint_id: str | None = None
        self.parent_checkpoint_id: str | None = None
        self.checkpoint_meta: dict[str, Any] | None = None
        # Draws initial noise when a caller passes none; seeded from the config so a fresh or freshly
        # loaded model produces the same sequence of samples.
        self.noise_generator = torch.Generator().manual_seed(config.noise_seed)

    @classmethod
    def resolve_config(cls, config: ModelConfig) -> ModelConfig:
        """``config`` with the fields it leaves to the model kind (None) set to ``kind_defaults``."""
        chosen = {k: v for k, v in cls.kind_defaults.items() if getattr(config, k, v) is None}
        return dataclasses.replace(config, **chosen) if chosen else config

    # --- construction hooks used by checkpoints -------------------------------------------------------

    def extra_metadata(self) -> dict[str, Any]:
        """JSON-ready, model-kind-specific facts a checkpoint must keep (e.g. a skill library's names)."""
        return {}

    @classmethod
    def from_parts(cls, config: ModelConfig, extra: Mapping[str, Any]) -> Self:
        """Rebuild an untrained model from a checkpoint's config and :meth:`extra_metadata`."""
        return cls(config)

    def update_extra(self, extra: Mapping[str, Any]) -> None:
        """Merge kind-specific facts into a loaded model before fine-tuning (e.g. new skills)."""
        if extra:
            raise ValueError(f"a {self.kind} model has no extra metadata to update (got {sorted(extra)})")

    def set_stats(self, stats: Stats) -> None:
        self.normalizer.set_stats(stats)

    def fit_text(self, texts: Sequence[str]) -> None:
        """Fit the text standardiser (if the config has one) on the distinct strings of a fresh model's data."""
        if self.text_standardizer is not None:
            if not texts:
                raise ValueError("text_norm 'standardize' needs the training strings; the data gave none")
            embeddings, _ = self.text_table.lookup(sorted(set(texts)))
            self.text_standardizer.fit(embeddings.to(self.device))

    @property
    def device(self) -> torch.device:
        return self.normalizer.stats[next(iter(self.normalizer.stats))].mean.device

    def tensor(self, value: Any, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """A batch array as a tensor on the model's device (read-only arrays, e.g. decoded off the wire, copied)."""
        array = np.asarray(value)
        if not array.flags.writeable:
            array = array.copy()
        return torch.as_tensor(array, dtype=dtype, device=self.device)

    @property
    def spec(self) -> ObservationSpec:
        c = self.config
        cameras = {name: (*c.image_size, 3) for name in c.cameras} if c.uses_images else {}
        return ObservationSpec(cameras=cameras, proprio_dim=c.proprio_dim,
                               objects_dim=c.objects_dim if c.uses_object_state else 0,
                               action_dim=c.action_dim, horizon=c.horizon, n_action_steps=c.n_action_steps)

    # --- features -> conditioning ---------------------------------------------------------------------

    def observations_to_batch(self, observations: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
        """Sim observations -> a checked, collated feature batch (the same shape a training batch has)."""
        spec = self.spec
        windows = []
        for obs in observations:
            features = observation_to_features(obs)
            spec.check_features(features)
            windows.append(features)
        return collate(windows)

    def encode(self, batch: Mapping[str, Any], augment_rng: np.random.Generator | None = None) -> torch.Tensor:
        """Collated features -> ``[B, cond_dim]``. ``augment_rng`` turns on training-time augmentation (image shift, state noise)."""
        clip = self.config.state_clip or None
        raw_proprio = self.tensor(batch[STATE])
        proprio = self._noisy(self.normalizer.normalize(STATE, raw_proprio, clip), augment_rng)
        objects = raw_objects = None
        if self.config.uses_object_state:
            raw_objects = self.tensor(batch[OBJECTS])
            objects = self._noisy(self.normalizer.normalize(OBJECTS, raw_objects, clip), augment_rng)
        derived = None
        if self.config.derived_state_dim:
            derived = self._noisy(derived_state_features(self.config, raw_proprio, raw_objects), augment_rng)
        images = {name: self.tensor(batch[image_key(name)], torch.uint8) for name in self.obs_encoder.cameras}
        embeddings, index = self.text_table.lookup(list(batch[TASK]))
        embeddings = embeddings.to(self.device)
        if self.text_standardizer is not None:
            embeddings = self.text_standardizer(embeddings)
        text = embeddings, index.to(self.device)
        return self.obs_encoder(proprio, objects, images, text, augment_rng if self.config.image_shift else None,
                                derived)

    def _noisy(self, normalized: torch.Tensor, rng: np.random.Generator | None) -> torch.Tensor:
        """Training-time state-noise augmentation (``config.state_noise``, normalised units); drawn with numpy
        from the training stream so a run stays reproducible from its seed."""
        if rng is None or not self.config.state_noise:
            return normalized
        noise = rng.standard_normal(tuple(normalized.shape), dtype=np.float32) * self.config.state_noise
        return normalized + torch.from_numpy(noise).to(normalized.device)

    def initial_noise(self, batch_size: int, shape: tuple[int, ...], noise: np.ndarray | None) -> torch.Tensor:
        """``noise`` checked against ``[batch_size, *shape]`` and flattened, or drawn from the model's generator."""
        if noise is None:
            # Drawn on the CPU generator whatever the device, so a seed means the same noise everywhere.
            drawn = torch.randn((batch_size, int(np.prod(shape))), generator=self.noise_generator)
            return drawn.to(self.device)
        array = np.asarray(noise, dtype=np.float32)
        if array.shape != (batch_size, *shape):
            raise ValueError(f"noise has shape {array.shape}, expected {(batch_size, *shape)}")
        if not np.isfinite(array).all():
            raise ValueError("noise contains NaN or inf")
        return self.tensor(array.reshape(batch_size, -1))

    @abstractmethod
    def loss(self, batch: Mapping[str, Any], rng: np.random.Generator) -> torch.Tensor:
        """Scalar training loss of a collated batch of windows."""

    def require_features(self, batch: Mapping[str, Any], names: Sequence[str], hint: str = "") -> None:
        """Fail on the first training batch, naming the feature, rather than deep inside a forward pass."""
        for name in names:
            if name not in batch:
                raise SpecMismatch(name, f"training windows lack it{hint}")

