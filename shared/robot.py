"""The robot interface the shooter and evaluators drive: a local sim, or one across the bus.

:class:`services.sim.robot.SimRobot` implements it in-process; :class:`RemoteRobot`
implements it over the bus, so code written against :class:`Robot` runs either way.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from shared.bus import Bus
from shared.messages import Command, Reply, Snapshot, StepRequest, StepResult


class Robot(ABC):
    """One robot's episode control. Implementations raise on bad input and leave state untouched."""

    robot_id: str

    @abstractmethod
    def reset(self, seed: int | None = None) -> StepResult:
        """Start a new episode (``seed`` None: the robot's next seed); returns the first observation."""

    @abstractmethod
    def step(self, actions: np.ndarray, source: str = "policy", segment: int = -1,
             value: float | None = None, stage: int = -1) -> StepResult:
        """Execute an N x 7 chunk (all validated before the first moves); the last observation comes back.

        ``source`` / ``segment`` / ``value`` / ``stage`` label the recorded frames (see StepRequest).
        """

    @abstractmethod
    def state(self) -> dict[str, Any]:
        """Privileged ground truth (stages, progress, failures): for the sim-truth judge and audits only."""

    @abstractmethod
    def snapshot(self) -> Snapshot:
        """Everything needed to continue exactly from here."""

    @abstractmethod
    def restore(self, snapshot: Snapshot) -> StepResult:
        """Rewind to ``snapshot``; returns the observation there."""

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """Task, stages, instruction, control rate, cameras and the action / state spec."""


class RemoteRobot(Robot):
    """A :class:`Robot` served by a sim service; errors surface as the bus's typed errors."""

    def __init__(self, bus: Bus, robot_id: str, timeout: float = 10.0):
        self.robot_id = robot_id
        key = lambda op: bus.keys.sim(robot_id, op)  # noqa: E731
        self._reset = bus.client(key("reset"), StepResult, "sim", timeout)
        self._step = bus.client(key("step"), StepResult, "sim", timeout)
        self._state = bus.client(key("state"), Reply, "sim", timeout)
        self._snapshot = bus.client(key("snapshot"), Snapshot, "sim", timeout)
        self._restore = bus.client(key("restore"), StepResult, "sim", timeout)
        self._info = bus.client(bus.keys.service_op("sim", robot_id, "info"), Reply, "sim", timeout)

    def wait_available(self, timeout: float) -> bool:
        return self._reset.wait_available(timeout)

    def reset(self, seed: int | None = None) -> StepResult:
        return self._reset.call(Command(name="reset", args={} if seed is None else {"seed": seed}))

    def step(self, actions: np.ndarray, source: str = "policy", segment: int = -1,
             value: float | None = None, stage: int = -1) -> StepResult:
        actions = np.asarray(actions, np.float32)
        return self._step.call(StepRequest(actions=actions[None] if actions.ndim == 1 else actions, source=source,
                                           segment=segment, value=value, stage=stage))

    def state(self) -> dict[str, Any]:
        return self._state.call(Command(name="state")).data

    def snapshot(self) -> Snapshot:
        return self._snapshot.call(Command(name="snapshot"))

    def restore(self, snapshot: Snapshot) -> StepResult:
        return self._restore.call(snapshot)

    def describe(self) -> dict[str, Any]:
        return self._info.call(Command(name="info")).data["robot"]
