"""The explicit task registry: name -> task class. Add a task here; nothing registers itself."""

from __future__ import annotations

from sim.tasks.base import Task
from sim.tasks.coffee import Coffee
from sim.tasks.drawer import Drawer
from sim.tasks.pick_sponge import PickSponge
from sim.tasks.sponge_wiping import SpongeWiping
from sim.tasks.stack3 import Stack3
from sim.tasks.sweeping import Sweeping

TASKS: dict[str, type[Task]] = {"stack3": Stack3, "drawer": Drawer, "pick_sponge": PickSponge, "coffee": Coffee,
                                "sponge_wiping": SpongeWiping, "sweeping": Sweeping}


def make_task(name: str) -> Task:
    try:
        return TASKS[name]()
    except KeyError:
        raise ValueError(f"unknown task {name!r}; registered: {sorted(TASKS)}") from None
