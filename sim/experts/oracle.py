"""The scripted experts as a skill library: an oracle for experiments that ask what perfect skills would give.

It satisfies the shooter's ``SkillLibrary`` interface (``descriptions``, ``sample``) but reads the sim it
acts on, so it runs in the sim's process (``bench/oracle_repairs.py``), never behind the bus.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from sim.experts.compose import make_stage_expert


class ExpertSkills:
    """A skill library whose every skill is its stage's scripted expert, acting on ``env`` (an oracle).

    A chunk is the expert's next ``horizon`` actions, found by running a copy of it ahead on the sim and
    restoring the sim's snapshot; the expert's own state then follows the actions the loop executed of
    that chunk. ``start_trial`` (called on each ``skill_start`` event) gives the next trial a fresh expert.
    """

    def __init__(self, env: Any, horizon: int, seed: int = 0):
        self.env, self.horizon = env, horizon
        self.rng = np.random.default_rng(seed)
        self._stage_of = {stage.name: i for i, stage in enumerate(env.task.stages)}
        self._expert: Any = None
        self._ahead: list[Any] = []
        self._sampled_at = -1

    def descriptions(self) -> dict[str, str]:
        return {stage.name: stage.description for stage in self.env.task.stages}

    def start_trial(self) -> None:
        self._expert, self._ahead = None, []

    def _copy(self, expert: Any) -> Any:
        """The expert's own state, sharing the task and the sim it reads with the original."""
        task = self.env.task
        return copy.deepcopy(expert, memo={id(task): task, id(task.physics): task.physics})

    def sample(self, skill: str, obs: dict[str, Any]) -> np.ndarray:
        env = self.env
        if skill not in self._stage_of:
            raise ValueError(f"no stage {skill!r} in task {env.task.name!r}; stages: {sorted(self._stage_of)}")
        if self._expert is None:
            self._expert = make_stage_expert(env.task, self._stage_of[skill], self.rng)
        else:
            executed = env.step_count - self._sampled_at
            if not 1 <= executed <= len(self._ahead):
                raise RuntimeError(f"{executed} actions ran since the last chunk of {len(self._ahead)}")
            self._expert = self._ahead[executed - 1]
        snapshot, ahead, actions = env.snapshot(), [], []
        running = self._copy(self._expert)
        with env.cameras_off():  # the look-ahead's observations are never used
            for _ in range(self.horizon):
                action = np.clip(running.act(), env.action_space.low, env.action_space.high)
                actions.append(action)
                ahead.append(self._copy(running))
                env.step(action)
        env.restore(snapshot)
        self._ahead, self._sampled_at = ahead, env.step_count
        return np.asarray(actions, np.float32)
