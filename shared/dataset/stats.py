"""Feature statistics: per episode (meta/episodes ``stats/<feature>/<stat>``) and aggregated (meta/stats.json).

Conventions follow LeRobot: every numeric/bool feature gets min, max, mean, std and count; images are
summarised per channel on values scaled to [0, 1] and written to stats.json with shape [3, 1, 1]
(so they broadcast over C, H, W). Float statistics ignore NaN (``value`` uses NaN for "not scored"),
so a float feature's ``count`` is its number of non-NaN frames; for everything else it is the number
of frames. Internally a stat is a flat float64 vector (length 3 for images).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

STAT_NAMES = ("min", "max", "mean", "std", "count")
Stats = dict[str, dict[str, np.ndarray]]


def column_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Stats of a [T] or [T, D] column; NaN entries are left out."""
    x = np.asarray(values, dtype=np.float64)
    x = x.reshape(len(x), -1)
    valid = ~np.isnan(x)
    count = valid.sum(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns give NaN stats, on purpose
        stats = {
            "min": np.nanmin(x, axis=0) if len(x) else np.full(x.shape[1], np.nan),
            "max": np.nanmax(x, axis=0) if len(x) else np.full(x.shape[1], np.nan),
            "mean": np.nanmean(x, axis=0),
            "std": np.nanstd(x, axis=0),
        }
    # count is per feature, like LeRobot's; elementwise counts only differ for NaN-bearing vectors
    stats["count"] = np.asarray([int(count.min()) if count.size else 0], dtype=np.float64)
    return stats


class ImageStatsAccumulator:
    """Per-channel 256-bin histograms over frames: exact stats at a few microseconds per frame
    (one bincount), so image stats cost nothing at commit time."""

    _OFFSETS = np.array([0, 256, 512], dtype=np.int32)
    _LEVELS = np.arange(256, dtype=np.float64)

    def __init__(self) -> None:
        self.frames = 0
        self.histogram = np.zeros(3 * 256, dtype=np.int64)

    def add(self, image: np.ndarray) -> None:
        binned = image.reshape(-1, 3).astype(np.int32) + self._OFFSETS
        self.histogram += np.bincount(binned.ravel(), minlength=3 * 256)
        self.frames += 1

    def result(self) -> dict[str, np.ndarray]:
        hist = self.histogram.reshape(3, 256).astype(np.float64)
        n = np.maximum(hist.sum(axis=1), 1.0)
        mean = hist @ self._LEVELS / n
        var = np.maximum(hist @ self._LEVELS**2 / n - mean**2, 0.0)
        present = hist > 0
        lo = np.where(present.any(axis=1), present.argmax(axis=1), 0)
        hi = np.where(present.any(axis=1), 255 - present[:, ::-1].argmax(axis=1), 0)
        return {
            "min": lo / 255.0, "max": hi / 255.0, "mean": mean / 255.0,
            "std": np.sqrt(var) / 255.0, "count": np.asarray([self.frames], dtype=np.float64),
        }


def aggregate(per_episode: list[Stats]) -> Stats:
    """Combine stats of disjoint sets of frames (episodes, or whole datasets): pooled mean and variance."""
    combined: Stats = {}
    keys = {k for stats in per_episode for k in stats}
    for key in sorted(keys):
        parts = [s[key] for s in per_episode if key in s and float(s[key]["count"][0]) > 0]
        if not parts:
            template = next(s[key] for s in per_episode if key in s)
            nan = np.full_like(np.asarray(template["mean"], dtype=np.float64), np.nan)
            combined[key] = {"min": nan, "max": nan, "mean": nan, "std": nan, "count": np.zeros(1)}
            continue
        counts = np.asarray([float(p["count"][0]) for p in parts])
        means = np.stack([np.asarray(p["mean"], dtype=np.float64) for p in parts])
        stds = np.stack([np.asarray(p["std"], dtype=np.float64) for p in parts])
        total = counts.sum()
        w = (counts / total).reshape(-1, *([1] * (means.ndim - 1)))
        mean = (w * means).sum(axis=0)
        var = (w * (stds**2 + (means - mean) ** 2)).sum(axis=0)
        combined[key] = {
            "min": np.min(np.stack([np.asarray(p["min"], dtype=np.float64) for p in parts]), axis=0),
            "max": np.max(np.stack([np.asarray(p["max"], dtype=np.float64) for p in parts]), axis=0),
            "mean": mean,
            "std": np.sqrt(np.maximum(var, 0.0)),
            "count": np.asarray([total]),
        }
    return combined


def to_stats_json(stats: Stats, features: dict[str, dict[str, Any]]) -> dict[str, dict[str, list]]:
    """stats.json content: images as [3, 1, 1], counts as [int], everything else as flat lists."""
    out: dict[str, dict[str, list]] = {}
    for key, s in stats.items():
        is_video = features.get(key, {}).get("dtype") == "video"
        entry: dict[str, list] = {}
        for name in STAT_NAMES:
            arr = np.asarray(s[name], dtype=np.float64)
            if name == "count":
                entry[name] = [int(arr.reshape(-1)[0])]
            elif is_video:
                entry[name] = arr.reshape(3, 1, 1).tolist()
            else:
                entry[name] = arr.reshape(-1).tolist()
        out[key] = entry
    return out


def from_stats_json(raw: dict[str, dict[str, list]]) -> Stats:
    """stats.json as numpy arrays, shapes as stored (images [3, 1, 1])."""
    return {key: {name: np.asarray(v, dtype=np.float64) for name, v in entry.items()} for key, entry in raw.items()}
