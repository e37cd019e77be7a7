"""Training windows: observation at frame t, action chunk t..t+H-1 with a padding mask.

``WindowDataset[k]`` returns::

    {
      "observation.<name>": f32[D] for every observation feature (cameras: u8[H, W, 3], unless images=False),
      "task": str,
      "action": f32[H, A],          # actions t..t+H-1; past the chunk's end padded with the last valid one
      "action_is_pad": bool[H],     # True where padded
      "stage": int, "value": float (NaN = not scored),
      "episode_index": int,         # within its source dataset
      "frame_index": int,           # t
      "source": int,                # which dataset of a merge (0 for a single dataset)
    }

The chunk ends at the episode's end; with ``accepted_repairs_only`` windows start only on frames of
accepted repair segments (segment_accepted and intervention) and the chunk also ends where that
segment ends, so nothing outside an accepted repair is imitated.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.dataset.layout import DatasetError
from shared.dataset.video import decode_frame

if TYPE_CHECKING:
    from shared.dataset.reader import DatasetReader

EpisodeSelector = Sequence[int] | Callable[[dict[str, Any]], bool] | None


@dataclass(frozen=True)
class WindowFilters:
    """Which windows a WindowDataset yields.

    ``episodes``: positions in ``reader.episodes`` or a predicate on an episode dict (e.g.
    ``lambda e: e["kind"] == "demo"``); None keeps all. ``accepted_repairs_only``: see module doc.
    ``images``: False leaves cameras out and never opens a video (state-only training).
    """

    episodes: EpisodeSelector = None
    accepted_repairs_only: bool = False
    images: bool = True


def select_episodes(reader: DatasetReader, which: EpisodeSelector) -> list[int]:
    """Positions in reader.episodes chosen by a list of positions or a predicate (None: all)."""
    if which is None:
        return list(range(reader.num_episodes))
    if callable(which):
        return [i for i, ep in enumerate(reader.episodes) if which(ep)]
    chosen = sorted({int(i) for i in which})
    for i in chosen:
        if not 0 <= i < reader.num_episodes:
            raise DatasetError(f"episode {i} out of range (0..{reader.num_episodes - 1})")
    return chosen


def _segment_ends(segment: np.ndarray, accepted: np.ndarray) -> np.ndarray:
    """For each frame of an accepted segment run, the (exclusive) frame index where that run ends."""
    n = len(segment)
    ends = np.zeros(n, dtype=np.int64)
    end = n
    for t in range(n - 1, -1, -1):
        if t == n - 1 or not (accepted[t + 1] and segment[t + 1] == segment[t]):
            end = t + 1
        ends[t] = end
    return ends


class WindowDataset:
    """Indexable, sized collection of training windows (a map-style dataset; wrap it for torch).

    Per-frame columns of the selected episodes are loaded up front (small). Cameras: when all selected
    episodes' decoded frames fit in ``image_cache_mb``, each episode is decoded whole on first use and
    kept (every frame is decoded once per process); otherwise each window seeks and decodes just its
    frame (~2 ms per camera at 96×96), so random access never thrashes a cache.
    ``sample_weights`` (float64, sums to 1) gives every source dataset a share proportional to its merge
    weight, uniform within a source -- feed it to a weighted sampler.
    """

    OBS_EXTRAS = ("stage", "value")

    def __init__(self, reader: DatasetReader, horizon: int, filters: WindowFilters, image_cache_mb: float = 1024):
        if horizon < 1:
            raise DatasetError(f"horizon must be >= 1, got {horizon}")
        self.reader, self.horizon, self.filters = reader, int(horizon), filters
        features = reader.features
        self.observation_keys = [k for k, f in features.items() if k.startswith("observation.")
                                 and (filters.images or f["dtype"] != "video")]
        self.image_keys = [k for k in self.observation_keys if features[k]["dtype"] == "video"]
        state_keys = [k for k in self.observation_keys if k not in self.image_keys]
        columns = [*state_keys, "action", *self.OBS_EXTRAS, "intervention", "segment_index", "segment_accepted"]
        self._columns: dict[int, dict[str, np.ndarray]] = {}
        starts, ends, positions = [], [], []
        for pos in select_episodes(reader, filters.episodes):
            cols = reader.load_columns(pos, columns)
            length = len(cols["action"])
            if filters.accepted_repairs_only:
                accepted = cols["segment_accepted"].astype(bool) & cols["intervention"].astype(bool)
                frames = np.flatnonzero(accepted)
                frame_ends = _segment_ends(cols["segment_index"], accepted)[frames]
            else:
                frames = np.arange(length)
                frame_ends = np.full(length, length)
            if len(frames):
                self._columns[pos] = cols
                positions.append(np.full(len(frames), pos))
                starts.append(frames)
                ends.append(frame_ends)
        self._episode = np.concatenate(positions) if positions else np.zeros(0, np.int64)
        self._start = np.concatenate(starts) if starts else np.zeros(0, np.int64)
        self._end = np.concatenate(ends) if ends else np.zeros(0, np.int64)
        self._cache: dict[int, dict[str, np.ndarray]] = {}
        frame_bytes = sum(int(np.prod(features[k]["shape"])) for k in self.image_keys)
        frames = sum(len(c["action"]) for c in self._columns.values())
        self.caches_images = frame_bytes * frames <= image_cache_mb * 2**20
        self.sample_weights = self._weights()

    def _weights(self) -> np.ndarray:
        if not len(self._episode):
            return np.zeros(0)
        sources = np.asarray([self.reader.episodes[p]["source"] for p in self._episode])
        weights = np.zeros(len(sources))
        for s, w in enumerate(self.reader.source_weights):
            mask = sources == s
            if mask.any():
                weights[mask] = w / mask.sum()
        total = weights.sum()
        if total <= 0:
            raise DatasetError("every selected window has merge weight 0")
        return weights / total

    def __len__(self) -> int:
        return len(self._start)

    def __iter__(self):
        for k in range(len(self)):
            yield self[k]

    def window_index(self) -> list[tuple[int, int, int]]:
        """(source, episode_index, frame_index) of every window, in order: where each one came from."""
        return [(self.reader.episodes[p]["source"], self.reader.episodes[p]["episode_index"], int(t))
                for p, t in zip(self._episode, self._start, strict=True)]

    def __getitem__(self, k: int) -> dict[str, Any]:
        if not -len(self) <= k < len(self):
            raise IndexError(f"window {k} out of range ({len(self)} windows)")
        pos, t, end = int(self._episode[k]), int(self._start[k]), int(self._end[k])
        cols = self._columns[pos]
        steps = t + np.arange(self.horizon)
        is_pad = steps >= end
        episode = self.reader.episodes[pos]
        item: dict[str, Any] = {k_: cols[k_][t] for k_ in self.observation_keys if k_ not in self.image_keys}
        for key in self.image_keys:
            item[key] = self._image(pos, key, t)
        item.update({
            "task": episode["task"],
            "action": cols["action"][np.minimum(steps, end - 1)],
            "action_is_pad": is_pad,
            "stage": int(cols["stage"][t]),
            "value": float(cols["value"][t]),
            "episode_index": int(episode["episode_index"]),
            "frame_index": t,
            "source": int(episode["source"]),
        })
        return item

    def _image(self, pos: int, key: str, t: int) -> np.ndarray:
        if not self.caches_images:
            return decode_frame(self.reader.video_path(pos, key), t, self.reader.fps)
        if pos not in self._cache:
            self._cache[pos] = {k: self.reader.load_video(pos, k) for k in self.image_keys}
        return self._cache[pos][key][t]
