"""Composing stage experts: the designated expert per primitive, and the full-task chain."""

from __future__ import annotations

import numpy as np

from sim.experts.base import Expert, Style
from sim.experts.coffee import InsertStickExpert
from sim.experts.drawer import CloseDrawerExpert, OpenDrawerExpert
from sim.experts.pick_place import PickExpert, PlaceExpert
from sim.experts.pour import PourExpert
from sim.experts.sweep import HangExpert, SweepExpert
from sim.experts.wipe import WipeExpert
from sim.tasks.base import Task

# primitive name -> expert class; a task's stages name their primitive
PRIMITIVE_EXPERTS: dict[str, type[Expert]] = {
    "pick": PickExpert,
    "place": PlaceExpert,
    "open_drawer": OpenDrawerExpert,
    "close_drawer": CloseDrawerExpert,
    "wipe": WipeExpert,
    "pour": PourExpert,
    "insert_stick": InsertStickExpert,
    "sweep": SweepExpert,
    "hang": HangExpert,
}


def make_stage_expert(task: Task, stage_index: int, rng: np.random.Generator, style: Style | None = None) -> Expert:
    """The designated expert for ``task.stages[stage_index]``, starting from the current state."""
    stage = task.stages[stage_index]
    try:
        cls = PRIMITIVE_EXPERTS[stage.primitive]
    except KeyError:
        raise ValueError(f"no expert for primitive {stage.primitive!r}; known: {sorted(PRIMITIVE_EXPERTS)}") from None
    return cls(task, stage, rng, style)


MAX_FINISH_STEPS = 20
REGRESSION_PATIENCE = 3


class TaskExpert:
    """Full-task demonstrator: each step, the expert of the first stage not yet achieved acts.

    Stages are judged from ground truth, so a regression (a knocked-over tower) sends the chain
    back to the stage that needs redoing. One ``Style`` is kept for the whole demonstration.
    """

    def __init__(self, task: Task, stage_index_fn, rng: np.random.Generator) -> None:
        self.task = task
        self._stage_index = stage_index_fn
        self.rng = rng
        self.style = Style.sample(rng)
        self.current: Expert | None = None
        self.current_index = -1
        self._finish_steps = 0
        self._regressed_steps = 0

    @classmethod
    def for_env(cls, env, rng: np.random.Generator) -> TaskExpert:
        """The full-task expert of an ``Env``, reading the current stage from its monitor."""
        return cls(env.task, lambda: env.monitor.stage_index, rng)

    def act(self) -> np.ndarray:
        index = min(self._stage_index(), len(self.task.stages) - 1)  # all done: the last one retreats
        # an earlier stage undone for a step or two (a jolt) is not worth abandoning the current one
        if index < self.current_index and self._regressed_steps < REGRESSION_PATIENCE:
            self._regressed_steps += 1
            return self.current.act()
        self._regressed_steps = 0
        # a stage just achieved: its expert finishes (lets go, retreats) before the next one starts
        finishing = index == self.current_index + 1 and self.current is not None and not self.current.done()
        if finishing and self._finish_steps < MAX_FINISH_STEPS:
            self._finish_steps += 1
            return self.current.act()
        if self.current is None or index != self.current_index:
            self._finish_steps = 0
            self.current = make_stage_expert(self.task, index, self.rng, self.style)
            self.current_index = index
        return self.current.act()
