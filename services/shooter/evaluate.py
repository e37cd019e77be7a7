"""Unaided evaluation: the task policy alone (no critic, judge or skills), scored by sim ground truth.

Episodes end at task success or the time limit. Success and temporal progress (consecutive
stages completed before the first failure) come from the robot's privileged ``state`` query,
which evaluation — unlike any policy, skill or value model — may read.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from services.shooter.interfaces import ChunkSource, model_observation
from services.shooter.metrics import Estimate, bootstrap
from shared.robot import Robot


@dataclasses.dataclass(frozen=True)
class EpisodeOutcome:
    seed: int
    success: bool
    progress: float  # temporal progress: consecutive stages before the first failure / number of stages
    steps: int
    failures: tuple[str, ...]  # kinds of the failure events, in order

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeOutcome:
        """The inverse of ``dataclasses.asdict`` (as an ``evaluate`` reply carries it)."""
        return cls(seed=int(data["seed"]), success=bool(data["success"]), progress=float(data["progress"]),
                   steps=int(data["steps"]), failures=tuple(data["failures"]))


def run_episode(robot: Robot, policy: ChunkSource, instruction: str, seed: int, n_exec: int = 8,
                on_step: Callable[[], None] | None = None) -> EpisodeOutcome:
    """One unaided episode, executing the first ``n_exec`` actions of each chunk."""
    if n_exec < 1:
        raise ValueError(f"n_exec must be >= 1 action per chunk, got {n_exec}")
    result = robot.reset(seed)
    obs, done = result.observation, result.done
    truth = robot.state()
    while not done and not truth["success"]:
        chunk = policy.sample(model_observation(obs, instruction))
        if n_exec > len(chunk):
            raise ValueError(f"n_exec {n_exec} is more than the policy's chunk of {len(chunk)} actions")
        result = robot.step(np.asarray(chunk, np.float32)[:n_exec], source="policy")
        obs, done = result.observation, result.done
        truth = robot.state()
        if on_step is not None:
            on_step()
    n = len(truth["stages"])
    return EpisodeOutcome(seed=seed, success=bool(truth["success"]),
                          progress=truth["progress_count_before_failure"] / n, steps=int(truth["step"]),
                          failures=tuple(e["kind"] for e in truth["failure_events"]))


@dataclasses.dataclass(frozen=True)
class Evaluation:
    success: Estimate
    progress: Estimate
    episodes: tuple[EpisodeOutcome, ...]

    def as_dict(self) -> dict[str, Any]:
        return {"success": self.success.as_dict(), "progress": self.progress.as_dict(),
                "episodes": [dataclasses.asdict(e) for e in self.episodes]}


def evaluate(robot: Robot, policy: ChunkSource, instruction: str, seeds: Sequence[int], n_exec: int = 8,
             progress: Callable[[EpisodeOutcome], None] | None = None) -> Evaluation:
    outcomes = []
    for seed in seeds:
        outcome = run_episode(robot, policy, instruction, seed, n_exec)
        outcomes.append(outcome)
        if progress is not None:
            progress(outcome)
    return summarize(outcomes)


def summarize(outcomes: Sequence[EpisodeOutcome]) -> Evaluation:
    """Success and progress estimates (bootstrap 95 % CIs) over the given episodes."""
    return Evaluation(success=bootstrap([float(o.success) for o in outcomes]),
                      progress=bootstrap([o.progress for o in outcomes]), episodes=tuple(outcomes))
