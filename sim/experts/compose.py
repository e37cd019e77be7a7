"""Composing stage experts: the designated expert per primitive, and the full-task chain."""

from __future__ import annotations

import numpy as np

from sim.experts.base import Expert, Style
from sim.experts.pick_place import PickExpert, PlaceExpert
from sim.tasks.base import Task

# primitive name -> expert class; a task's stages name their primitive
PRIMITIVE_EXPERTS: dict[str, type[Expert]] = {
    "pick": PickExpert,
    "place": PlaceExpert,
}


def make_stage_expert(task: Task, stage_index: int, rng: np.random.Generator, style: Style | None = None) -> Expert:
    """The designated expert for ``task.stages[stage_index]``, starting from the current state."""
    stage = task.stages[stage_index]
    try:
        cls = PRIMITIVE_EXPERTS[stage.primitive]
    except KeyError:
        raise ValueError(f"no expert for primitive {stage.primitive!r}; known: {sorted(PRIMITIVE_EXPERTS)}") from None
    return cls(task, stage, rng, style)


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

    def act(self) -> np.ndarray:
        index = self._stage_index()
        if index >= len(self.task.stages):
            index = len(self.task.stages) - 1  # all done: the last expert keeps retreating
        if self.current is None or index != self.current_index:
            self.current = make_stage_expert(self.task, index, self.rng, self.style)
            self.current_index = index
        return self.current.act()
