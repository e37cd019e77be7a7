"""Random draws a shared service makes for its robots: one seeded stream per episode.

A model server draws the initial noise of requests that bring none from it, the sim-truth judge its
emulated mistakes.

A flow model's chunk (or value estimate) is a function of its observation and its initial noise. A server
that drew every request's noise from one generator would hand it out in arrival order, and with several
robots that order is a race: a run on two robots would differ from its rerun even with identical
observations. A robot's requests to one service come one at a time (it waits for a chunk before asking
again), so a stream per robot gives each request the same noise whatever the other robots do.

Where the episode was reset with a known seed (a sim; the observation carries it), the robot's stream
starts afresh with every episode, seeded by the service's seed and the episode's: an episode's draws then
depend on nothing but its seed and its own requests. Not on which robot played it, nor on the episodes
played before it, so a run resumed after a crash repeats an uninterrupted one, and seeds dealt to two
robots play as they would on one. A robot without seeds (a real one) keeps one stream across its episodes.
Together with fixed-size batches (``Batcher(pad=True)``: a row's float rounding then does not depend on its
neighbours) a multi-robot run repeats to the bit.
"""

from __future__ import annotations

import dataclasses
import threading
import zlib
from typing import Any

import numpy as np

SEEDED_EPISODE = 1  # entropy tags: a seeded episode's stream and a robot's can never coincide
UNSEEDED_ROBOT = 0


@dataclasses.dataclass(frozen=True)
class EpisodeRef:
    """Who a draw is for: a robot, its episode index and the seed the episode was reset with (-1: none)."""

    robot_id: str
    episode: int = -1
    seed: int = -1

    @classmethod
    def of(cls, observation: Any) -> EpisodeRef:
        """From a wire :class:`shared.messages.Observation` (or anything with the same three attributes)."""
        return cls(observation.robot_id, observation.episode, observation.seed)


class EpisodeStreams:
    """One generator per robot, restarted for each seeded episode, all derived from ``seed``; safe to draw
    from several threads."""

    def __init__(self, seed: int):
        self.seed = int(seed)
        self._streams: dict[str, tuple[tuple[int, int] | None, np.random.Generator]] = {}
        self._lock = threading.Lock()

    def _stream(self, ref: EpisodeRef) -> np.random.Generator:
        episode = (ref.episode, ref.seed) if ref.seed >= 0 else None
        entry = self._streams.get(ref.robot_id)
        if entry is not None and entry[0] == episode:
            return entry[1]
        if episode is not None:
            entropy = [self.seed, SEEDED_EPISODE, ref.seed]
        else:
            # crc32, not hash(): Python's string hash changes with every interpreter (PYTHONHASHSEED).
            entropy = [self.seed, UNSEEDED_ROBOT, zlib.crc32(ref.robot_id.encode("utf-8"))]
        stream = np.random.default_rng(np.random.SeedSequence(entropy))
        self._streams[ref.robot_id] = (episode, stream)
        return stream

    def normal(self, ref: EpisodeRef, shape: tuple[int, ...]) -> np.ndarray:
        """The next standard-normal float32 ``shape`` of ``ref``'s stream."""
        with self._lock:
            return self._stream(ref).standard_normal(shape, dtype=np.float32)

    def uniform(self, ref: EpisodeRef, count: int) -> np.ndarray:
        """The next ``count`` uniform draws in [0, 1) of ``ref``'s stream."""
        with self._lock:
            return self._stream(ref).random(count)


def scaled(noise: np.ndarray, scale: float) -> np.ndarray:
    """A standard-normal draw at std ``scale`` (a chunk server's ``noise_scale``); at 1 the draw itself, so a
    server at the default gives the chunks it gave before the setting existed."""
    return noise if scale == 1.0 else (noise * np.float32(scale)).astype(noise.dtype, copy=False)


class EpisodeNoise:
    """A local chunk source (a loaded policy or skill) that draws the noise of a request bringing none as a model
    server does, from the request's episode stream and at its ``noise_scale``: an in-process evaluation then plays
    the episodes a one-robot stack plays (``obs`` as :func:`services.shooter.interfaces.model_observation` makes it)."""

    def __init__(self, model: Any, scale: float = 1.0):
        if not 0.0 <= scale <= 1.0:
            raise ValueError(f"noise scale must be in [0, 1], got {scale}")
        self.model, self.scale = model, scale
        self.streams = EpisodeStreams(model.config.noise_seed)

    def sample(self, obs: dict[str, Any], noise: np.ndarray | None = None) -> np.ndarray:
        if noise is None:
            ref = EpisodeRef(obs.get("robot_id", "local"), obs.get("episode", -1), obs.get("seed", -1))
            noise = scaled(self.streams.normal(ref, self.model.noise_shape), self.scale)
        return self.model.sample(obs, noise)
