"""Training data from datasets: D_0 ∪ R_0 ∪ … as one window collection, each part with its own filter.

Windows are drawn uniformly over the union (the paper's D_{k+1}); a part's ``weight`` multiplies the
chance of each of its windows (Sirius-style up-weighting of repairs when asked for).

A part is a dataset directory plus what to take from it: ``all`` frames (demonstrations), or
only ``repairs`` — the accepted, skill-executed segments of rollouts the judge confirmed
complete (the paper's retained R_k), relabelled with the task instruction (the episode's task).
Each part is one ``source`` of the result, so per-source weights (Sirius-style) apply.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.dataset import DatasetReader

TAKE = ("all", "repairs")


@dataclass(frozen=True)
class DataPart:
    """One dataset of a training mix."""

    path: str  # dataset directory (LeRobot v3 layout)
    take: str = "all"  # "all" frames, or only accepted "repairs" of judge-confirmed complete rollouts
    weight: float = 1.0  # sampling weight of each of this part's windows (1: the plain union of the data)
    kinds: tuple[str, ...] = ()  # episode kinds to keep (e.g. ("demo",)); empty = any
    episodes: tuple[int, ...] = ()  # positions of the episodes to keep (e.g. a training split); empty = all

    def __post_init__(self) -> None:
        if self.take not in TAKE:
            raise ValueError(f"take {self.take!r} must be one of {TAKE}")
        if not self.weight > 0:
            raise ValueError(f"weight must be positive, got {self.weight}")

    def keeps(self, position: int, episode: Mapping[str, Any]) -> bool:
        """Whether episode ``position`` of this part's dataset belongs to the mix."""
        if self.episodes and position not in self.episodes:
            return False
        if self.kinds and episode.get("kind") not in self.kinds:
            return False
        return retained(episode) if self.take == "repairs" else True

    @classmethod
    def parse(cls, text: str) -> DataPart:
        """``PATH[:take[:weight]]``, e.g. ``data/r0:repairs:2``."""
        path, *rest = text.split(":")
        take = rest[0] if rest else "all"
        weight = float(rest[1]) if len(rest) > 1 else 1.0
        return cls(path=path, take=take, weight=weight)


def retained(episode: Mapping[str, Any]) -> bool:
    """A shooting rollout whose completion the judge confirmed: its accepted repairs are kept."""
    verdict = episode.get("judge_verdict") or {}
    return episode.get("kind") == "shooting" and bool(verdict.get("complete")) and not (
        (episode.get("meta") or {}).get("incomplete"))


class MixedWindows:
    """Several WindowDatasets as one: ``sources`` = part index, ``sample_weights`` = part weights."""

    def __init__(self, parts: Sequence[Any], weights: Sequence[float]):
        non_empty = [(p, w) for p, w in zip(parts, weights, strict=True) if len(p)]
        if not non_empty:
            raise ValueError("every part of the training mix is empty")
        self.parts = [p for p, _ in non_empty]
        self.part_sources = [i for i, (p, _) in enumerate(zip(parts, weights, strict=True)) if len(p)]
        self.offsets = np.cumsum([0] + [len(p) for p in self.parts])
        self.sources = np.concatenate([np.full(len(p), s, np.int64) for p, s in zip(self.parts, self.part_sources,
                                                                                    strict=True)])
        self.sample_weights = np.concatenate([np.full(len(p), float(w)) for p, w in non_empty])

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, index: int) -> dict[str, Any]:
        part = int(np.searchsorted(self.offsets, index, side="right") - 1)
        window = dict(self.parts[part][index - int(self.offsets[part])])
        window["source"] = self.part_sources[part]
        return window


def in_memory(windows: Any, source: int):
    """State-only windows as arrays: the trainer then draws a batch with one index per feature."""
    from services.learning import ArrayWindows
    from services.learning.features import collate

    batch = collate([windows[i] for i in range(len(windows))])
    tasks = batch.pop("task")
    batch["source"] = np.full(len(windows), source, np.int64)
    return ArrayWindows({k: v for k, v in batch.items() if isinstance(v, np.ndarray)}, tasks)


def policy_windows(parts: Sequence[DataPart], horizon: int, images: bool) -> tuple[Any, DatasetReader]:
    """Windows for a policy or skill model, plus a reader over all parts (for normalisation stats)."""
    readers = [DatasetReader(p.path) for p in parts]
    windows = []
    for part, reader in zip(parts, readers, strict=True):
        chosen = [i for i, ep in enumerate(reader.episodes) if part.keeps(i, ep)]
        windows.append(reader.windows(horizon=horizon, episodes=chosen, images=images,
                                      accepted_repairs_only=part.take == "repairs"))
    merged = DatasetReader.merge([p.path for p in parts])
    weights = [p.weight for p in parts]
    if images:
        return MixedWindows(windows, weights), merged
    from services.learning import ArrayWindows

    used = [(i, w) for i, w in enumerate(windows) if len(w)]
    if not used:
        raise ValueError("every part of the training mix is empty")
    mixed = ArrayWindows.concatenate([in_memory(w, i) for i, w in used])
    mixed.sample_weights = np.concatenate([np.full(len(w), float(weights[i])) for i, w in used])
    return mixed, merged


def failure_steps(episode: Mapping[str, Any]) -> list[int]:
    """Ground-truth failure times of a labelled episode (from the sim, stored in its metadata).

    A failure the sim detected after the episode's last recorded frame (step == length) happened
    during that frame's action, so it is dated to that frame.
    """
    events = episode.get("failure_events") or []
    last = int(episode.get("length", 0)) - 1
    steps = (int(e["step"]) for e in events if isinstance(e, Mapping) and "step" in e)
    return sorted({min(step, last) if last >= 0 else step for step in steps})


def value_training_windows(parts: Sequence[DataPart], horizon: int, images: bool, stride: int = 2):
    """Value-model windows from labelled episodes: target +0.5, or -0.5 from H steps before a failure."""
    from services.learning import ArrayWindows, value_windows

    pieces = []
    for source, part in enumerate(parts):
        reader = DatasetReader(part.path)
        for position, episode in enumerate(reader.episodes):
            if not part.keeps(position, episode):
                continue
            data = reader.load_episode(position, images=images)
            arrays = {k: v for k, v in data.items() if k.startswith("observation.") or k == "action"}
            pieces.append(value_windows(arrays, episode["task"], failure_steps(episode), horizon, stride, source))
    if not pieces:
        raise ValueError("no labelled episodes for the value model in " + ", ".join(p.path for p in parts))
    return ArrayWindows.concatenate(pieces), DatasetReader.merge([p.path for p in parts])
