"""DatasetReader: episodes and training windows from one dataset or a merge of several (D_0 ∪ R_0 ∪ …).

Only committed episodes are visible (episode_index < info.json's total_episodes); leftovers of a
crashed writer are ignored. Everything returned is numpy (no torch here: the trainer wraps it).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from shared.dataset import layout as L
from shared.dataset.layout import DatasetError
from shared.dataset.meta import (
    episode_public,
    episode_stats,
    episodes_location,
    read_episode_rows,
    read_parquet,
    read_tasks,
)
from shared.dataset.stats import Stats, aggregate, from_stats_json, to_stats_json
from shared.dataset.video import decode_video
from shared.dataset.windows import WindowDataset, WindowFilters

log = logging.getLogger("shared.dataset")


class _Source:
    """One dataset directory: its info, tasks and committed episode rows."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.info: dict[str, Any] = {}
        self.rows: list[dict[str, Any]] = []
        self.tasks: list[str] = []
        self._stats: Stats | None = None
        self.refresh()

    def refresh(self) -> list[dict[str, Any]]:
        """Take in the episodes committed since this source was read; returns their rows. Reads the
        episodes files from the one holding the last known row on: a commit costs one file, not all."""
        info = L.load_json(self.root / L.INFO_PATH)
        for key in ("codebase_version", "fps", "features", "total_episodes", "total_frames", "chunks_size"):
            if key not in info:
                raise DatasetError(f"{self.root / L.INFO_PATH}: missing key {key!r}")
        if info["codebase_version"] != L.CODEBASE_VERSION:
            raise DatasetError(f"{self.root / L.INFO_PATH}: codebase_version {info['codebase_version']!r}, "
                               f"expected {L.CODEBASE_VERSION!r}")
        committed = int(info["total_episodes"])
        start = episodes_location(self.rows[-1]) if self.rows else (0, 0)
        known = len(self.rows)
        rows = [r for r in read_episode_rows(self.root, start) if known <= r["episode_index"] < committed]
        if [r["episode_index"] for r in rows] != list(range(known, committed)):
            raise DatasetError(f"{self.root / L.EPISODES_DIR}: rows for episodes {known}..{committed - 1} "
                               "are not all present")
        committed_tasks = int(info.get("total_tasks", 0))
        if len(self.tasks) != committed_tasks:  # tasks.parquet may also hold an interrupted commit's task
            self.tasks = read_tasks(self.root)[:committed_tasks]
        self.info = info
        self.rows += rows
        self._stats = None
        return rows

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        return self.info["features"]

    def stats(self) -> Stats:
        if self._stats is None:
            path = self.root / L.STATS_PATH
            raw = L.load_json(path)
            frames = int(self.info["total_frames"])
            counted = raw.get("index", {}).get("count", [None])[0] if isinstance(raw, dict) else None
            if counted != frames:
                # a writer mid-commit (or killed between stats.json and info.json) leaves this; rebuild
                log.info("%s counts %s frames, dataset has %d: recomputing from episode stats", path, counted, frames)
                agg = aggregate([episode_stats(r, self.features) for r in self.rows]) if self.rows else {}
                raw = to_stats_json(agg, self.features)
            self._stats = from_stats_json(raw)
        return self._stats


def _feature_signature(features: dict[str, dict[str, Any]]) -> dict[str, tuple[str, tuple[int, ...]]]:
    return {k: (f["dtype"], tuple(f["shape"])) for k, f in features.items()}


class DatasetReader:
    """Read-only view of one dataset (``DatasetReader(root)``) or several (``DatasetReader.merge``).

    ``episodes``: list of episode metadata dicts, in order (source 0's episodes first, …); a position in
    this list is the ``episode`` argument of :meth:`load_episode` and of the ``episodes`` filter. Each dict
    has ``source`` (position of its dataset in the merge), ``episode_index`` (within its dataset), ``task``,
    ``length``, ``kind``, ``round``, ``success``, ``progress``, ``failure_events``, ``judge_verdict``,
    ``policy_checkpoint``, ``meta`` and the LeRobot index columns.
    """

    def __init__(self, root: str | Path | None = None, *, _sources: list[_Source] | None = None,
                 _weights: Sequence[float] | None = None):
        self._sources = _sources if _sources is not None else [_Source(root)]  # type: ignore[arg-type]
        first = self._sources[0]
        for src in self._sources[1:]:
            if src.info["fps"] != first.info["fps"]:
                raise DatasetError(f"{src.root}: fps {src.info['fps']} differs from {first.root}'s {first.info['fps']}")
            if _feature_signature(src.features) != _feature_signature(first.features):
                raise DatasetError(f"{src.root}: features differ from {first.root}'s; cannot merge")
        weights = [1.0] * len(self._sources) if _weights is None else [float(w) for w in _weights]
        if len(weights) != len(self._sources) or any(w < 0 for w in weights) or sum(weights) <= 0:
            raise DatasetError(f"weights {list(weights)} must be one non-negative number per dataset, not all 0")
        self.source_weights = weights
        self.episodes: list[dict[str, Any]] = []
        self._locations: list[tuple[int, dict[str, Any]]] = []  # (source, storage row) per position
        for s, src in enumerate(self._sources):
            self._append(s, src.rows)

    def _append(self, source: int, rows: list[dict[str, Any]]) -> None:
        for row in rows:
            self.episodes.append({**episode_public(row), "source": source})
            self._locations.append((source, row))

    def refresh(self) -> int:
        """Take in the episodes a writer committed since this reader was made (one dataset only: a
        merge's positions would shift); returns how many. Costs one episodes file, not the dataset."""
        if len(self._sources) != 1:
            raise DatasetError(f"refresh reads one dataset; this reader merges {len(self._sources)}")
        rows = self._sources[0].refresh()
        self._append(0, rows)
        return len(rows)

    @classmethod
    def merge(cls, roots: Sequence[str | Path], weights: Sequence[float] | None = None) -> DatasetReader:
        """One reader over several datasets with the same fps and features.

        ``weights`` (one per dataset) set each dataset's share of :attr:`WindowDataset.sample_weights`.
        """
        if not roots:
            raise DatasetError("merge needs at least one dataset")
        return cls(_sources=[_Source(r) for r in roots], _weights=weights)

    # ------------------------------------------------------------ metadata

    @property
    def roots(self) -> list[Path]:
        return [s.root for s in self._sources]

    @property
    def info(self) -> dict[str, Any]:
        """meta/info.json of the (first) dataset."""
        return self._sources[0].info

    @property
    def fps(self) -> int:
        return int(self._sources[0].info["fps"])

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        return self._sources[0].features

    @property
    def video_keys(self) -> list[str]:
        return L.video_keys(self.features)

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    @property
    def num_frames(self) -> int:
        return sum(int(e["length"]) for e in self.episodes)

    @property
    def tasks(self) -> list[list[str]]:
        """Per source: its task strings by task_index."""
        return [s.tasks for s in self._sources]

    @property
    def stats(self) -> Stats:
        """meta/stats.json as numpy arrays ({feature: {min, max, mean, std, count}}; images [3, 1, 1],
        scaled to [0, 1]); for a merge, the pooled stats of all datasets."""
        if len(self._sources) == 1:
            return self._sources[0].stats()
        return aggregate([s.stats() for s in self._sources])

    # ------------------------------------------------------------ data

    def data_path(self, episode: int) -> Path:
        s, row = self._location(episode)
        src = self._sources[s]
        return src.root / L.data_relpath(row["episode_index"], int(src.info["chunks_size"]))

    def video_path(self, episode: int, key: str) -> Path:
        s, row = self._location(episode)
        src = self._sources[s]
        return src.root / L.video_relpath(key, row["episode_index"], int(src.info["chunks_size"]))

    def load_columns(self, episode: int, columns: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Per-frame (non-video) columns of one episode: vectors [T, D], scalars [T], strings [T]."""
        s, row = self._location(episode)
        path = self.data_path(episode)
        table = read_parquet(path, columns=list(columns) if columns is not None else None)
        if table.num_rows != int(row["length"]):
            raise DatasetError(f"{path}: {table.num_rows} rows, episode {row['episode_index']} has length {row['length']}")
        out: dict[str, np.ndarray] = {}
        for name in table.column_names:
            if name not in self.features:
                continue
            out[name] = _column_to_numpy(table.column(name), self.features[name], path)
        if "episode_index" in out and not np.all(out["episode_index"] == row["episode_index"]):
            raise DatasetError(f"{path}: episode_index column does not match episode {row['episode_index']}")
        return out

    def load_video(self, episode: int, key: str) -> np.ndarray:
        """Decoded frames of camera ``key`` for one episode: uint8 [T, H, W, 3]."""
        _, row = self._location(episode)
        path = self.video_path(episode, key)
        frames = decode_video(path)
        if len(frames) != int(row["length"]):
            raise DatasetError(f"{path}: {len(frames)} frames, episode {row['episode_index']} has length {row['length']}")
        return frames

    def load_episode(self, episode: int, images: bool = True) -> dict[str, Any]:
        """Every column of one episode as numpy (+ decoded cameras when ``images``), plus ``task`` (str)
        and ``source`` (int). ``episode`` is a position in :attr:`episodes`."""
        out: dict[str, Any] = dict(self.load_columns(episode))
        if images:
            for key in self.video_keys:
                out[key] = self.load_video(episode, key)
        out["task"] = self.task_of(episode)
        out["source"] = self._location(episode)[0]
        return out

    def task_of(self, episode: int) -> str:
        return self.episodes[episode]["task"]

    def windows(self, horizon: int = 16, filters: WindowFilters | None = None, *, image_cache_mb: float = 1024,
                **filter_kwargs: Any) -> WindowDataset:
        """Training windows (see :class:`WindowDataset`); filters as a WindowFilters or as its keywords:
        ``episodes`` (list of positions or predicate on an episode dict), ``accepted_repairs_only``,
        ``images``."""
        if filters is not None and filter_kwargs:
            raise DatasetError("pass either filters=WindowFilters(...) or filter keywords, not both")
        return WindowDataset(self, horizon, filters or WindowFilters(**filter_kwargs), image_cache_mb)

    def _location(self, episode: int) -> tuple[int, dict[str, Any]]:
        if not 0 <= episode < len(self._locations):
            raise DatasetError(f"episode {episode} out of range (0..{len(self._locations) - 1})")
        return self._locations[episode]


def _column_to_numpy(column: pa.ChunkedArray, spec: dict[str, Any], path: Path) -> np.ndarray:
    column = column.combine_chunks()
    dtype = spec["dtype"]
    try:
        if dtype == "string":
            return np.asarray(column.to_pylist(), dtype=object)
        if spec["shape"] == [1]:
            return column.to_numpy(zero_copy_only=False)
        values = column.flatten().to_numpy(zero_copy_only=False)
        return values.reshape(len(column), int(spec["shape"][0]))
    except (pa.ArrowException, ValueError) as exc:
        raise DatasetError(f"{path}: column does not match feature spec {spec} ({exc})") from None
