"""Observation encoders: state MLP, per-camera CNN with spatial softmax, and their fusion with the text.

All inputs arrive already normalised (proprio, objects) or as raw uint8 images; the output is one
``cond_dim`` feature vector per observation that conditions a flow head.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from services.learning.config import ModelConfig


def mlp(in_dim: int, hidden_dim: int, out_dim: int, num_hidden: int) -> nn.Sequential:
    """``num_hidden`` Linear+SiLU blocks then a Linear to ``out_dim``."""
    layers: list[nn.Module] = []
    width = in_dim
    for _ in range(num_hidden):
        layers += [nn.Linear(width, hidden_dim), nn.SiLU()]
        width = hidden_dim
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


class SpatialSoftmax(nn.Module):
    """Feature maps -> expected (x, y) image coordinates of ``num_keypoints`` learned keypoints.

    Keeps *where* things are, which manipulation needs and global average pooling throws away.
    """

    def __init__(self, in_channels: int, num_keypoints: int):
        super().__init__()
        self.to_keypoints = nn.Conv2d(in_channels, num_keypoints, kernel_size=1)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        logits = self.to_keypoints(maps)
        batch, k, h, w = logits.shape
        attention = logits.flatten(2).softmax(-1).view(batch, k, h, w)
        ys = torch.linspace(-1.0, 1.0, h, device=maps.device, dtype=maps.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=maps.device, dtype=maps.dtype)
        expected_x = (attention.sum(2) * xs).sum(-1)
        expected_y = (attention.sum(3) * ys).sum(-1)
        return torch.cat([expected_x, expected_y], dim=-1)


class CameraEncoder(nn.Module):
    """Small stride-2 CNN + spatial softmax for one camera; uint8 ``[B, H, W, 3]`` -> ``[B, 2K]``."""

    def __init__(self, channels: tuple[int, ...], num_keypoints: int):
        super().__init__()
        layers: list[nn.Module] = []
        width = 3
        for index, out in enumerate(channels):
            kernel = 5 if index == 0 else 3
            layers += [nn.Conv2d(width, out, kernel, stride=2, padding=kernel // 2),
                       nn.GroupNorm(min(8, out), out), nn.SiLU()]
            width = out
        self.backbone = nn.Sequential(*layers)
        self.pool = SpatialSoftmax(width, num_keypoints)
        self.out_dim = 2 * num_keypoints

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.pool(self.backbone(images))


def images_to_float(images: torch.Tensor) -> torch.Tensor:
    """uint8 ``[B, H, W, 3]`` -> float ``[B, 3, H, W]`` centred on 0."""
    return images.permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5)


def random_shift(images: torch.Tensor, pad: int, rng: np.random.Generator) -> torch.Tensor:
    """DrQ-style augmentation: shift each image by up to ``pad`` pixels (edge-replicated), per sample."""
    if pad == 0:
        return images
    batch, _, height, width = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    device = images.device
    shifts = torch.from_numpy(rng.integers(0, 2 * pad + 1, size=(batch, 2))).float().to(device)
    # Integer pixel shifts expressed in grid_sample's [-1, 1] coordinates of the padded image.
    ys = torch.linspace(-1.0, 1.0, height + 2 * pad, device=device)[:height]
    xs = torch.linspace(-1.0, 1.0, width + 2 * pad, device=device)[:width]
    step_y, step_x = 2.0 / (height + 2 * pad - 1), 2.0 / (width + 2 * pad - 1)
    grid_y = ys.view(1, height, 1) + (shifts[:, 0] * step_y).view(batch, 1, 1)
    grid_x = xs.view(1, 1, width) + (shifts[:, 1] * step_x).view(batch, 1, 1)
    grid = torch.stack([grid_x.expand(batch, height, width), grid_y.expand(batch, height, width)], dim=-1)
    return F.grid_sample(padded, grid, mode="nearest", align_corners=True)


# proprio layout (sim.spec.PROPRIO_NAMES): TCP position first, then its rotation vector (top-down: yaw = rz)
_EE_POSITION = slice(0, 3)
_EE_YAW = 5


def derived_state_features(config: ModelConfig, proprio: torch.Tensor, objects: torch.Tensor | None) -> torch.Tensor:
    """Raw proprio ``[B, P]`` and object state ``[B, O]`` -> ``[B, config.derived_state_dim]``: each configured
    object position minus the TCP's (in ``relative_scale`` units), then sin / cos of yaw and 2 x yaw."""
    parts = []
    if config.relative_positions:
        ee = proprio[:, _EE_POSITION]
        rel = torch.stack([objects[:, i:i + 3] - ee for i in config.relative_positions], dim=1)
        rel = rel.flatten(1) / config.relative_scale
        parts.append(rel.clamp(-config.state_clip, config.state_clip) if config.state_clip else rel)
    if config.yaw_features:
        yaw = proprio[:, _EE_YAW:_EE_YAW + 1]
        parts += [yaw.sin(), yaw.cos(), (2 * yaw).sin(), (2 * yaw).cos()]
    return torch.cat(parts, dim=-1) if parts else proprio.new_zeros((len(proprio), 0))


class ObservationEncoder(nn.Module):
    """Fuses proprio, object state (state modes), camera features (rgb modes) and the text embedding.

    The text enters through its own input projection, applied to each distinct string of a batch once
    (a batch holds a handful of instructions, repeated), then gathered: the same function as
    concatenating it with the other inputs, without projecting 384 numbers per window.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.cameras = nn.ModuleDict(
            {name: CameraEncoder(config.cnn_channels, config.cnn_keypoints) for name in config.cameras}
            if config.uses_images else {}
        )
        if config.masked_proprio:  # not persistent: the checkpoint's tensors stay as they were; the config rebuilds it
            keep = torch.ones(config.proprio_dim)
            keep[list(config.masked_proprio)] = 0.0
            self.register_buffer("proprio_keep", keep, persistent=False)
        if config.masked_objects:
            keep = torch.ones(config.objects_dim)
            keep[list(config.masked_objects)] = 0.0
            self.register_buffer("objects_keep", keep, persistent=False)
        in_dim = config.proprio_dim
        if config.uses_object_state:
            in_dim += config.objects_dim
        in_dim += config.derived_state_dim
        in_dim += sum(encoder.out_dim for encoder in self.cameras.values())
        self.features_in = nn.Linear(in_dim, config.hidden_dim)
        self.text_in = nn.Linear(config.text_dim, config.hidden_dim, bias=False)
        layers: list[nn.Module] = []
        for _ in range(config.encoder_layers):
            layers += [nn.SiLU(), nn.Linear(config.hidden_dim, config.hidden_dim)]
        self.out = nn.Sequential(*layers, nn.SiLU(), nn.Linear(config.hidden_dim, config.cond_dim))

    def forward(self, proprio: torch.Tensor, objects: torch.Tensor | None, images: dict[str, torch.Tensor],
                text: tuple[torch.Tensor, torch.Tensor], augment_rng: np.random.Generator | None = None,
                derived: torch.Tensor | None = None) -> torch.Tensor:
        """``text`` is (distinct embeddings ``[U, text_dim]``, index ``[B]`` of each window's row); ``derived``
        the ``config.derived_state_dim`` features of :func:`derived_state_features`."""
        parts = [proprio * self.proprio_keep if self.config.masked_proprio else proprio]
        if self.config.uses_object_state:
            parts.append(objects * self.objects_keep if self.config.masked_objects else objects)
        if self.config.derived_state_dim:
            parts.append(derived)
        for name, encoder in self.cameras.items():
            pixels = images_to_float(images[name])
            if augment_rng is not None:
                pixels = random_shift(pixels, self.config.image_shift, augment_rng)
            parts.append(encoder(pixels))
        embeddings, index = text
        text_hidden = self.text_in(embeddings)
        if len(embeddings) > 1:  # one distinct string broadcasts over the batch as it is
            text_hidden = text_hidden[index]
        return self.out(self.features_in(torch.cat(parts, dim=-1)) + text_hidden)
