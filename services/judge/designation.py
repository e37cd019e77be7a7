"""Which library skill is designated for each stage of a task (paper §3: one primitive per stage).

The judge's inputs name stages, not their primitives, so the designation is looked up in the
task definitions (:mod:`sim.registry`): the registered task whose ordered stage names are exactly
the request's. This is task structure any demonstrator knows, not privileged scene state.
A stage's designated skill is the library skill named like the stage itself (a per-stage skill)
or, failing that, like the stage's primitive (a shared primitive such as ``pick``).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence


@functools.lru_cache(maxsize=64)
def stage_primitives(stage_names: tuple[str, ...]) -> tuple[str, ...] | None:
    """The primitives of the registered task with exactly these stages, or None if no task matches."""
    from sim.registry import TASKS  # deferred: the judge's model backends never need the sim otherwise

    for task_cls in TASKS.values():
        if tuple(stage.name for stage in task_cls.stages) == stage_names:
            return tuple(stage.primitive for stage in task_cls.stages)
    return None


def designated_skills(stage_names: Sequence[str], skill_names: Iterable[str]) -> tuple[str | None, ...]:
    """Per stage: the library skill designated for it, or None where none is known or in the library."""
    library = set(skill_names)
    primitives = stage_primitives(tuple(stage_names)) or (None,) * len(stage_names)
    designated: list[str | None] = []
    for stage, primitive in zip(stage_names, primitives, strict=True):
        if stage in library:
            designated.append(stage)
        elif primitive is not None and primitive in library:
            designated.append(primitive)
        else:
            designated.append(None)
    return tuple(designated)
