"""Feature normalisation from dataset stats, kept inside the model so a checkpoint carries its own.

Stats come from the dataset layer as ``{feature: {"mean", "std", "min", "max"}}`` (numpy arrays). They
live in buffers of :class:`Normalizer`, so they are saved in the safetensors file with the weights and a
policy can never be run with the statistics of a different dataset than it was trained on.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
import torch
from torch import nn

STAT_NAMES = ("mean", "std", "min", "max")
# A near-constant feature (a cube's tilt quaternion component, an EE roll that never changes in the demos)
# must not turn sensor-level jitter into large inputs: scales are floored at 1 cm / ~0.01 rad.
_MIN_SCALE = 1e-2

Stats = Mapping[str, Mapping[str, np.ndarray]]


def _module_key(feature: str) -> str:
    return feature.replace(".", "__")


class _FeatureStats(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.register_buffer("min", -torch.ones(dim))
        self.register_buffer("max", torch.ones(dim))


class Normalizer(nn.Module):
    """Normalises named features with ``mean_std`` (z-score) or ``min_max`` (to [-1, 1]).

    Built with identity stats (mean 0, std 1, range [-1, 1]); :meth:`set_stats` loads real ones. The mode
    per feature is fixed at construction because it is part of the model's config, not of its data.
    """

    def __init__(self, dims: Mapping[str, int], modes: Mapping[str, str] | None = None):
        super().__init__()
        self.modes = {feature: (modes or {}).get(feature, "mean_std") for feature in dims}
        self.stats = nn.ModuleDict({_module_key(f): _FeatureStats(d) for f, d in dims.items()})

    @property
    def features(self) -> tuple[str, ...]:
        return tuple(self.modes)

    def _stats(self, feature: str) -> _FeatureStats:
        try:
            return self.stats[_module_key(feature)]  # type: ignore[return-value]
        except KeyError:
            raise KeyError(f"no normalisation stats for feature {feature!r}; have {list(self.modes)}") from None

    def set_stats(self, stats: Stats) -> None:
        """Copy dataset stats in; every feature of this normaliser must be present with matching shapes."""
        for feature in self.modes:
            if feature not in stats:
                raise KeyError(f"dataset stats lack feature {feature!r} (have {sorted(stats)})")
            module = self._stats(feature)
            for name in STAT_NAMES:
                if name not in stats[feature]:
                    raise KeyError(f"dataset stats for {feature!r} lack {name!r}")
                value = torch.as_tensor(np.asarray(stats[feature][name], dtype=np.float32)).reshape(-1)
                buffer = getattr(module, name)
                if value.shape != buffer.shape:
                    raise ValueError(f"stats {feature}.{name} has shape {tuple(value.shape)}, model expects {tuple(buffer.shape)}")
                buffer.copy_(value)

    def widen_range(self, stats: Stats) -> None:
        """Grow the stored [min, max] of ``mean_std`` features to cover ``stats`` (new data when fine-tuning).

        Their normalisation reads only mean and std, so this moves nothing the network sees; it widens the
        range sampled actions are clipped to, so a repair that went where the first demos never did can
        be imitated. ``min_max`` features are left alone: for them the range *is* the normalisation.
        """
        for feature, mode in self.modes.items():
            if mode != "mean_std" or feature not in stats:
                continue
            module = self._stats(feature)
            low = torch.as_tensor(np.asarray(stats[feature]["min"], dtype=np.float32)).reshape(-1)
            high = torch.as_tensor(np.asarray(stats[feature]["max"], dtype=np.float32)).reshape(-1)
            module.min.copy_(torch.minimum(module.min, low.to(module.min.device)))
            module.max.copy_(torch.maximum(module.max, high.to(module.max.device)))

    def as_numpy(self) -> dict[str, dict[str, list[float]]]:
        """Stats as JSON-ready lists (for checkpoint metadata a human can read)."""
        return {
            feature: {name: getattr(self._stats(feature), name).tolist() for name in STAT_NAMES}
            for feature in self.modes
        }

    def _scale_shift(self, feature: str) -> tuple[torch.Tensor, torch.Tensor]:
        s = self._stats(feature)
        if self.modes[feature] == "min_max":
            half_range = ((s.max - s.min) / 2).clamp_min(_MIN_SCALE)
            return half_range, (s.max + s.min) / 2
        return s.std.clamp_min(_MIN_SCALE), s.mean

    def clip_to_range(self, feature: str, x: torch.Tensor) -> torch.Tensor:
        s = self._stats(feature)
        return torch.maximum(torch.minimum(x, s.max), s.min)

    def normalize(self, feature: str, x: torch.Tensor, clip: float | None = None) -> torch.Tensor:
        """``clip`` bounds the result to [-clip, clip]: a rare outlier (a tipped cube) stays a strong but
        finite input instead of dominating every layer it passes through."""
        scale, shift = self._scale_shift(feature)
        out = (x - shift) / scale
        return out if clip is None else out.clamp(-clip, clip)

    def unnormalize(self, feature: str, x: torch.Tensor) -> torch.Tensor:
        scale, shift = self._scale_shift(feature)
        return x * scale + shift


def compute_stats(arrays: Mapping[str, np.ndarray], features: Iterable[str],
                  mask: Mapping[str, np.ndarray] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Stats over the last axis of each array (all leading axes pooled); ``mask`` drops padded entries.

    The dataset layer normally supplies stats; this is for in-memory data (tests, synthetic benches).
    """
    out: dict[str, dict[str, np.ndarray]] = {}
    for feature in features:
        values = np.asarray(arrays[feature], dtype=np.float64)
        if mask is not None and feature in mask:
            values = values[~np.asarray(mask[feature], dtype=bool)]
        flat = values.reshape(-1, values.shape[-1])
        out[feature] = {
            "mean": flat.mean(0).astype(np.float32), "std": flat.std(0).astype(np.float32),
            "min": flat.min(0).astype(np.float32), "max": flat.max(0).astype(np.float32),
        }
    return out
