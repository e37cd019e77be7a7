"""Value-model supervision from labelled episodes, and the trigger audit against ground truth.

Targets (paper §3.1): +0.5 while execution is going well, -0.5 from one action horizon before a recorded
failure onward, so the detector learns to fire while a skill can still repair the stage. Failure steps
come from the sim's ground truth (the step at which a stage's failure predicate first held).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from services.learning.features import (
    ACTION,
    POST_CHUNK_STATE,
    STATE,
    VALUE_TARGET,
    ArrayWindows,
)

SUCCESS_TARGET = 0.5
FAILURE_TARGET = -0.5


def value_targets(episode_length: int, failure_steps: Sequence[int], horizon: int) -> np.ndarray:
    """float32 ``[episode_length]``: +0.5, and -0.5 from ``first failure - horizon`` (clipped at 0) to the end.

    Only the first failure matters: from then on the episode is already labelled as failing.
    """
    if episode_length < 1 or horizon < 1:
        raise ValueError(f"episode_length and horizon must be >= 1, got {episode_length}, {horizon}")
    for step in failure_steps:
        if not 0 <= step < episode_length:
            raise ValueError(f"failure step {step} outside the episode [0, {episode_length})")
    targets = np.full(episode_length, SUCCESS_TARGET, dtype=np.float32)
    if len(failure_steps):
        targets[max(0, min(failure_steps) - horizon):] = FAILURE_TARGET
    return targets


def value_windows(episode: Mapping[str, np.ndarray], task: str, failure_steps: Sequence[int], horizon: int,
                  stride: int = 1, source: int = 0) -> ArrayWindows:
    """One episode's per-frame arrays (``observation.*`` ``[T, ...]``, ``action [T, A]``) -> value windows.

    A window at step t holds the observation at t, the executed chunk ``action[t : t + H]`` (padded by
    repeating the last action, LeRobot-style), the target at t and the proprio at ``min(t + H, T - 1)``.
    """
    length = len(episode[ACTION])
    windows = ArrayWindows.from_episode(episode, task, horizon, stride, source)
    starts = np.arange(0, length, stride)
    windows.arrays[VALUE_TARGET] = value_targets(length, failure_steps, horizon)[starts]
    post_chunk = np.minimum(starts + horizon, length - 1)
    windows.arrays[POST_CHUNK_STATE] = np.asarray(episode[STATE], dtype=np.float32)[post_chunk]
    return windows


@dataclass(frozen=True)
class ScoredEpisode:
    """A held-out episode's value scores at the steps where a chunk was proposed, with its ground truth."""

    length: int
    failure_steps: tuple[int, ...]
    chunk_starts: np.ndarray  # int [K]
    values: np.ndarray  # float [K]


@dataclass(frozen=True)
class TriggerReport:
    """Trigger audit. Positive class = "failure within a horizon" (target -0.5), predicted = V < tau.

    Undefined ratios (no positives predicted, no failure episodes, ...) are NaN, never a flattering 0 or 1.
    """

    chunks: int
    accuracy: float
    precision: float
    recall: float
    failure_episodes: int
    failures_caught: float  # fraction of failure episodes with a trigger in [failure - H, failure)
    success_episodes: int
    false_alarm_episodes: float  # fraction of failure-free episodes with any trigger

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator else float("nan")


def trigger_report(episodes: Sequence[ScoredEpisode], horizon: int, threshold: float = 0.0) -> TriggerReport:
    true_pos = false_pos = true_neg = false_neg = 0
    caught = failures = alarms = successes = 0
    for episode in episodes:
        labels = value_targets(episode.length, episode.failure_steps, horizon)[episode.chunk_starts] < 0
        triggers = np.asarray(episode.values) < threshold
        true_pos += int(np.sum(triggers & labels))
        false_pos += int(np.sum(triggers & ~labels))
        true_neg += int(np.sum(~triggers & ~labels))
        false_neg += int(np.sum(~triggers & labels))
        if episode.failure_steps:
            failures += 1
            first = min(episode.failure_steps)
            window = (episode.chunk_starts >= first - horizon) & (episode.chunk_starts < first)
            caught += int(np.any(triggers & window))
        else:
            successes += 1
            alarms += int(np.any(triggers))
    total = true_pos + false_pos + true_neg + false_neg
    return TriggerReport(
        chunks=total, accuracy=_ratio(true_pos + true_neg, total), precision=_ratio(true_pos, true_pos + false_pos),
        recall=_ratio(true_pos, true_pos + false_neg), failure_episodes=failures,
        failures_caught=_ratio(caught, failures), success_episodes=successes,
        false_alarm_episodes=_ratio(alarms, successes),
    )


def score_episode(model, episode: Mapping[str, np.ndarray], task: str, failure_steps: Sequence[int],
                  stride: int) -> ScoredEpisode:
    """Score an episode's executed chunks every ``stride`` steps with a value model (``score_features``)."""
    horizon = model.config.horizon
    windows = value_windows(episode, task, failure_steps, horizon, stride=stride)
    estimate = model.score_features(windows.get_batch(np.arange(len(windows))))
    return ScoredEpisode(length=len(episode[ACTION]), failure_steps=tuple(failure_steps),
                         chunk_starts=np.arange(0, len(episode[ACTION]), stride), values=estimate.value)
