"""Bus clients with the same interface as the local models (no torch needed to use them).

* :class:`PolicyClient` — ``sample(obs, noise=None) -> float32 [H, A]`` and ``sample_batch`` like a
  :class:`services.learning.ChunkPolicy`; ``last_checkpoint`` names the checkpoint that answered.
* :class:`SkillLibraryClient` — ``descriptions()`` and ``sample(skill, obs)``, the shooter's
  :class:`services.shooter.interfaces.SkillLibrary`.
* :class:`ValueClient` — ``value(obs, chunk) -> float`` (the shooter's Critic) and ``score``.

``obs`` is the models' dict (``cameras``, ``state``, ``instruction``), optionally with
``robot_id`` / ``step`` / ``time`` / ``episode`` for the server's logs. The default transport is
``stream`` (lowest latency; these keys have one server each), see :mod:`shared.bus.rpc`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shared.bus import Bus
from shared.messages import (
    ActionChunk,
    Command,
    Observation,
    PolicyRequest,
    Reply,
    ValueRequest,
    ValueScore,
)


def to_observation(obs: dict[str, Any] | Observation) -> Observation:
    if isinstance(obs, Observation):
        return obs
    return Observation(robot_id=obs.get("robot_id", "client"), step=int(obs.get("step", 0)),
                       time=float(obs.get("time", 0.0)), episode=int(obs.get("episode", -1)),
                       seed=int(obs.get("seed", -1)),
                       cameras=dict(obs.get("cameras") or {}), state=dict(obs["state"]))


class PolicyClient:
    """A task policy (or one skill) served at ``key``."""

    def __init__(self, bus: Bus, key: str, service: str = "policy", timeout: float = 10.0,
                 transport: str = "stream", instruction: str | None = None):
        self._client = bus.client(key, ActionChunk, service, timeout, transport=transport)
        self.instruction = instruction
        self.last_checkpoint = ""

    def wait_available(self, timeout: float) -> bool:
        return self._client.wait_available(timeout)

    def sample(self, obs: dict[str, Any], noise: np.ndarray | None = None) -> np.ndarray:
        instruction = self.instruction if self.instruction is not None else obs.get("instruction", "")
        noise = None if noise is None else np.asarray(noise, np.float32)
        reply = self._client.call(PolicyRequest(observation=to_observation(obs), instruction=instruction,
                                                noise=noise))
        self.last_checkpoint = reply.checkpoint
        return reply.actions

    def sample_batch(self, observations: Sequence[dict[str, Any]], noise: np.ndarray | None = None) -> np.ndarray:
        return np.stack([self.sample(obs, None if noise is None else noise[i]) for i, obs in enumerate(observations)])


class SkillLibraryClient:
    """The skills server: one key per skill, plus the library listing."""

    def __init__(self, bus: Bus, instance: str = "0", timeout: float = 10.0, transport: str = "stream"):
        self.bus, self.timeout, self.transport = bus, timeout, transport
        self._list = bus.client(bus.keys.service_op("skills", instance, "list"), Reply, "skills", timeout)
        self._skills: dict[str, PolicyClient] = {}
        self._descriptions: dict[str, str] | None = None
        self.last_checkpoint = ""

    def wait_available(self, timeout: float) -> bool:
        return self._list.wait_available(timeout)

    def descriptions(self) -> dict[str, str]:
        if self._descriptions is None:
            data = self._list.call(Command(name="list")).data
            self._descriptions = dict(data["skills"])
        return dict(self._descriptions)

    def sample(self, skill: str, obs: dict[str, Any], noise: np.ndarray | None = None) -> np.ndarray:
        if skill not in self._skills:
            self._skills[skill] = PolicyClient(self.bus, self.bus.keys.skill(skill), f"skill {skill}",
                                               self.timeout, self.transport)
        chunk = self._skills[skill].sample(obs, noise)
        self.last_checkpoint = self._skills[skill].last_checkpoint
        return chunk


class ValueClient:
    """The value critic of one task."""

    def __init__(self, bus: Bus, task: str, timeout: float = 10.0, transport: str = "stream"):
        self._client = bus.client(bus.keys.value(task), ValueScore, "value", timeout, transport=transport)

    def wait_available(self, timeout: float) -> bool:
        return self._client.wait_available(timeout)

    def score(self, obs: dict[str, Any], chunk: np.ndarray) -> ValueScore:
        return self._client.call(ValueRequest(observation=to_observation(obs), actions=np.asarray(chunk, np.float32),
                                              instruction=obs.get("instruction", "")))

    def value(self, obs: dict[str, Any], chunk: np.ndarray) -> float:
        return self.score(obs, chunk).value
