"""One training loop for every model kind: task policy, skill library, value model.

``train`` builds a fresh model from a config (weights initialised from the seed) or loads a parent
checkpoint to fine-tune (the paper's "update the policy from its previous checkpoint" on
D_{k+1} = D_0 ∪ R_0 ∪ ... ∪ R_k), samples batches of windows (optionally weighted by data source, as
Sirius weights interventions), optimises the model's own loss with AdamW, and writes a checkpoint. Given
the same seed, data and thread count it produces the same weights.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm.auto import tqdm

from services.learning.base import LearnedModel
from services.learning.checkpoint import MODEL_KINDS, CheckpointInfo, load_checkpoint, save_checkpoint
from services.learning.config import ModelConfig, TrainConfig
from services.learning.features import (
    ACTION,
    ACTION_IS_PAD,
    OBJECTS,
    RELATIVE_ACTION,
    SOURCE,
    STATE,
    ArrayWindows,
    collate,
    to_relative,
)
from services.learning.normalize import Stats, compute_stats
from services.learning.text import resolve_text_encoder


class WindowDataset(Protocol):
    """What the trainer reads. ``get_batch(indices)`` (collated batch) and ``sources`` (int per window) are
    optional fast paths; without them windows are fetched one by one and sources read from each window."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Mapping[str, Any]: ...


@dataclass(frozen=True)
class TrainResult:
    checkpoint_path: Path
    checkpoint_id: str
    losses: list[tuple[int, float]]  # (step, mean loss over the preceding log interval)
    model: LearnedModel
    samples_per_second: float


class WindowSampler:
    """Batches of window indices drawn with replacement, window i with probability proportional to weight i."""

    def __init__(self, weights: np.ndarray, rng: np.random.Generator):
        weights = np.asarray(weights, dtype=np.float64)
        if weights.ndim != 1 or len(weights) == 0 or np.any(weights < 0) or not np.isfinite(weights).all():
            raise ValueError("window weights must be a non-empty vector of finite non-negative numbers")
        if weights.sum() <= 0:
            raise ValueError("all windows have zero sampling weight")
        self.cdf = np.cumsum(weights) / weights.sum()
        self.rng = rng

    def sample(self, batch_size: int) -> np.ndarray:
        return np.minimum(np.searchsorted(self.cdf, self.rng.random(batch_size), side="right"), len(self.cdf) - 1)


def window_weights(dataset: WindowDataset, config: TrainConfig) -> np.ndarray:
    """Per-window sampling weights: the dataset's own (``sample_weights``, e.g. a merge's per-source shares;
    uniform if it has none), times ``config.source_weights`` for the sources it lists (Sirius-style)."""
    base = getattr(dataset, "sample_weights", None)
    weights = np.ones(len(dataset)) if base is None else np.asarray(base, dtype=np.float64).copy()
    if config.source_weights:
        sources = _sources(dataset)
        for source, weight in config.source_weights:
            weights[sources == source] *= weight
    return weights


def end_window_weights(dataset: WindowDataset, end_weight: float) -> np.ndarray:
    """``end_weight`` for the windows at an episode's last frame (every chunk step after the first padded), 1
    elsewhere; all ones for datasets whose padding is not in memory."""
    weights = np.ones(len(dataset))
    if isinstance(dataset, ArrayWindows) and ACTION_IS_PAD in dataset.arrays and end_weight != 1.0:
        pad = np.asarray(dataset.arrays[ACTION_IS_PAD], dtype=bool)
        weights[pad[:, 1:].all(axis=1)] = end_weight
    return weights


def dataset_fingerprint(dataset: WindowDataset) -> str | None:
    """SHA-256 of an in-memory dataset's arrays and tasks; ``None`` for other datasets (pass a hash instead)."""
    if not isinstance(dataset, ArrayWindows):
        return None
    digest = hashlib.sha256()
    for key in sorted(dataset.arrays):
        array = np.ascontiguousarray(dataset.arrays[key])
        digest.update(f"{key}:{array.dtype.str}:{array.shape}".encode())
        digest.update(array.tobytes())
    digest.update("\x00".join(dataset.tasks.tolist()).encode())
    return digest.hexdigest()


def stats_from_windows(dataset: ArrayWindows) -> dict[str, dict[str, np.ndarray]]:
    """Normalisation stats of an in-memory dataset (padded action steps excluded), with the TCP-relative
    chunks' (``RELATIVE_ACTION``) where the windows have both proprio and actions."""
    features = [f for f in (STATE, OBJECTS, ACTION) if f in dataset.arrays]
    mask = {ACTION: dataset.arrays[ACTION_IS_PAD]} if ACTION_IS_PAD in dataset.arrays else None
    stats = compute_stats(dataset.arrays, features, mask)
    if STATE in dataset.arrays and ACTION in dataset.arrays:
        stats[RELATIVE_ACTION] = relative_action_stats(dataset)
    return stats


RELATIVE_STATS_WINDOWS = 4096  # windows measured for relative-action stats when they are not in memory
FUSED_ADAM_DEVICES = ("cpu", "cuda")  # where torch has a fused AdamW kernel


def relative_action_stats(dataset: WindowDataset, seed: int = 0) -> dict[str, np.ndarray]:
    """Stats of the chunks relative to their window's TCP (padded steps excluded); a dataset without arrays in
    memory is measured on a seeded sample of its windows."""
    if isinstance(dataset, ArrayWindows):
        actions, proprio = dataset.arrays[ACTION], dataset.arrays[STATE]
        pad = dataset.arrays.get(ACTION_IS_PAD)
    else:
        count = min(len(dataset), RELATIVE_STATS_WINDOWS)
        picked = np.random.default_rng(seed).choice(len(dataset), size=count, replace=False)
        windows = [dataset[int(i)] for i in np.sort(picked)]
        actions = np.stack([w[ACTION] for w in windows])
        proprio = np.stack([w[STATE] for w in windows])
        pad = np.stack([w[ACTION_IS_PAD] for w in windows]) if ACTION_IS_PAD in windows[0] else None
    relative = to_relative(np.asarray(actions, np.float32), np.asarray(proprio, np.float32))
    arrays = {RELATIVE_ACTION: relative}
    return compute_stats(arrays, [RELATIVE_ACTION], None if pad is None else {RELATIVE_ACTION: pad})[RELATIVE_ACTION]


def _build_fresh(kind: str, config: ModelConfig, stats: Stats | None, dataset: WindowDataset,
                 model_extra: Mapping[str, Any] | None, seed: int) -> LearnedModel:
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r} (known: {sorted(MODEL_KINDS)})")
    encoder = resolve_text_encoder(config.text_encoder, config.text_dim)
    config = MODEL_KINDS[kind].resolve_config(dataclasses.replace(config, text_encoder=encoder))
    if stats is None:
        if not isinstance(dataset, ArrayWindows):
            raise ValueError("pass the dataset's normalisation stats (only in-memory windows can be measured here)")
        stats = stats_from_windows(dataset)
    if config.relative_actions and RELATIVE_ACTION not in stats:
        stats = {**stats, RELATIVE_ACTION: relative_action_stats(dataset, seed)}
    torch.manual_seed(seed)
    model = MODEL_KINDS[kind].from_parts(config, model_extra or {})
    model.set_stats(stats)
    if config.text_norm == "standardize":
        model.fit_text(_training_strings(dataset, model_extra or {}))
    return model


def _distinct_tasks(dataset: WindowDataset) -> list[str] | None:
    """The distinct instructions of windows that list them (in-memory windows); None for those that do not."""
    tasks = getattr(dataset, "tasks", None)
    return None if tasks is None else sorted(set(np.asarray(tasks).tolist()))


def _training_strings(dataset: WindowDataset, model_extra: Mapping[str, Any]) -> list[str]:
    """The instructions a fresh model is trained on: the windows' own, else a skill library's descriptions
    (what its windows are labelled with)."""
    tasks = _distinct_tasks(dataset)
    return tasks if tasks is not None else sorted(set((model_extra.get("skills") or {}).values()))


def ema_decay_at(step: int, decay: float) -> float:
    """The EMA's decay after optimiser step ``step`` (1-based): warmed up as ``(1 + step) / (10 + step)``
    (diffusers' / LeRobot's schedule) so the average forgets the random initialisation; a fixed 0.999 over
    3,000 steps would still hold 0.999 ** 3000 = 5 % of it."""
    return min(decay, (1 + step) / (10 + step))


def _lr_factor(step: int, config: TrainConfig) -> float:
    if step < config.warmup_steps:
        return (step + 1) / config.warmup_steps
    if config.lr_schedule == "constant":
        return 1.0
    progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
    return config.min_lr_ratio + (1 - config.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def _batch_fetcher(dataset: WindowDataset):
    get_batch = getattr(dataset, "get_batch", None)
    if get_batch is not None:
        return get_batch
    return lambda indices: collate([dataset[int(i)] for i in indices])


def _sources(dataset: WindowDataset) -> np.ndarray:
    sources = getattr(dataset, "sources", None)
    if sources is not None:
        return np.asarray(sources)
    if hasattr(dataset, "window_index"):  # shared.dataset.WindowDataset: (source, episode, frame) per window
        return np.array([source for source, _, _ in dataset.window_index()])
    return np.array([int(dataset[i].get(SOURCE, 0)) for i in range(len(dataset))])


def train(dataset: WindowDataset, config: TrainConfig, out_dir: Path | str, *, kind: str = "policy",
          model_config: ModelConfig | None = None, parent: Path | str | None = None, stats: Stats | None = None,
          model_extra: Mapping[str, Any] | None = None, dataset_ids: Sequence[str] = (),
          dataset_hash: str | None = None) -> TrainResult:
    """Train (``fit``) and write the model as a checkpoint under ``out_dir``."""
    model, info = fit(dataset, config, kind=kind, model_config=model_config, parent=parent, stats=stats,
                      model_extra=model_extra, dataset_ids=dataset_ids, dataset_hash=dataset_hash)
    path = save_checkpoint(model, out_dir, info)
    return TrainResult(checkpoint_path=path, checkpoint_id=path.name, losses=list(info.losses), model=model,
                       samples_per_second=info.extra["samples_per_second"])


def fit(dataset: WindowDataset, config: TrainConfig, *, kind: str = "policy",
        model_config: ModelConfig | None = None, parent: Path | str | None = None, stats: Stats | None = None,
        model_extra: Mapping[str, Any] | None = None, dataset_ids: Sequence[str] = (),
        dataset_hash: str | None = None) -> tuple[LearnedModel, CheckpointInfo]:
    """Train from scratch (``model_config``) or fine-tune ``parent``; returns the model (in eval mode) and the
    provenance its checkpoint records (losses, and ``extra["samples_per_second"]``).

    From scratch, ``stats`` are the dataset's normalisation stats (measured here for in-memory windows) and
    ``model_extra`` the kind-specific facts (e.g. ``{"skills": {name: description}}``). Fine-tuning keeps the
    parent's config, normalisation and text table (a policy's action space must not shift under it) and
    records the parent's id; the new data's stats only widen the action range samples are clipped to, and
    ``model_extra`` updates the parent's (e.g. to add a skill).
    """
    if len(dataset) == 0:
        raise ValueError("cannot train on an empty dataset")
    if parent is not None:
        if model_config is not None:
            raise ValueError("fine-tuning keeps the parent's model config; do not pass model_config too")
        model = load_checkpoint(parent, kind=kind)
        if not isinstance(model, LearnedModel):
            raise ValueError(f"{parent} is a skill set: fine-tune it member by member (services.trainer.jobs.run)")
        model.parent_checkpoint_id = model.checkpoint_id
        model.update_extra(model_extra or {})
        if stats is None and isinstance(dataset, ArrayWindows):
            stats = stats_from_windows(dataset)
        if stats is not None:
            model.normalizer.widen_range(stats)
        start_step = int((model.checkpoint_meta or {}).get("step", 0))
    elif model_config is not None:
        model = _build_fresh(kind, model_config, stats, dataset, model_extra, config.seed)
        start_step = 0
    else:
        raise ValueError("give a model_config (from scratch) or a parent checkpoint (fine-tune)")

    # Weights before the in-memory copy: they may come from a merge's shares, which the copy does not keep.
    weights = window_weights(dataset, config)
    dataset = _materialized(dataset, config)
    if getattr(model, "supervises_padding", False):
        weights = weights * end_window_weights(dataset, config.end_weight)
    model.to(config.device)
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(config.num_threads)
    try:
        losses, samples_per_second = _optimise(model, dataset, weights, config)
    finally:
        torch.set_num_threads(previous_threads)
    info = CheckpointInfo(step=start_step + config.steps, losses=losses, dataset_ids=dataset_ids,
                          dataset_hash=dataset_hash or dataset_fingerprint(dataset), train_config=config.to_dict(),
                          extra={"samples_per_second": samples_per_second})
    return model, info


def _has_images(window: Mapping[str, Any]) -> bool:
    return any(isinstance(v, np.ndarray) and v.dtype == np.uint8 and v.ndim == 3 for v in window.values())


def _materialized(dataset: WindowDataset, config: TrainConfig) -> WindowDataset:
    if (config.materialize_state_windows and getattr(dataset, "get_batch", None) is None
            and not _has_images(dataset[0])):
        return ArrayWindows.from_windows(dataset)
    return dataset


def _optimise(model: LearnedModel, dataset: WindowDataset, weights: np.ndarray,
              config: TrainConfig) -> tuple[list[tuple[int, float]], float]:
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    sampler = WindowSampler(weights, rng)
    tasks = _distinct_tasks(dataset)
    if tasks is not None:  # embed every instruction in one encoder call rather than batch by batch
        model.text_table.lookup(tasks)
    fetch = _batch_fetcher(dataset)

    decay = [p for p in model.parameters() if p.ndim >= 2]
    no_decay = [p for p in model.parameters() if p.ndim < 2]
    # Fused: one kernel over all parameters instead of a Python loop of small ops per parameter tensor;
    # measured here on the Stack-3 policy (400 steps of 256): ~30 % less time per step on this CPU.
    fused = next(model.parameters()).device.type in FUSED_ADAM_DEVICES
    optimizer = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                                   {"params": no_decay, "weight_decay": 0.0}], lr=config.lr, fused=fused)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: _lr_factor(step, config))
    ema = [p.detach().clone() for p in model.parameters()] if config.ema_decay else None

    model.train()
    losses: list[tuple[int, float]] = []
    interval: list[float] = []
    started = time.perf_counter()
    bar = tqdm(range(1, config.steps + 1), desc=f"train {model.kind}", disable=not config.progress, leave=False)
    for step in bar:
        loss = model.loss(fetch(sampler.sample(config.batch_size)), rng)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        scheduler.step()
        if ema is not None:
            with torch.no_grad():
                decay = ema_decay_at(step, config.ema_decay)
                for shadow, param in zip(ema, model.parameters(), strict=True):
                    shadow.lerp_(param, 1 - decay)
        interval.append(loss.item())
        if step % config.log_every == 0 or step == config.steps:
            losses.append((step, float(np.mean(interval))))
            interval.clear()
            bar.set_postfix(loss=f"{losses[-1][1]:.4f}")
    elapsed = time.perf_counter() - started
    if ema is not None:
        with torch.no_grad():
            for shadow, param in zip(ema, model.parameters(), strict=True):
                param.copy_(shadow)
    model.eval()
    return losses, config.steps * config.batch_size / elapsed
