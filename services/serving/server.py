"""What the policy, skills and value servers share: a hot-swappable model slot and batching.

A :class:`ModelService` loads its checkpoint at start (or waits for one to be announced),
follows the model's latched checkpoint key and reloads in the background when a new one is
announced. A batch takes the model that is current when it starts, so a reload never fails
or drops a request in flight, and every reply names the checkpoint that produced it. A request
that brings no initial noise gets the next draw of its episode's own stream (:meth:`ModelService.noise`).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from services.serving.batcher import Batcher
from services.serving.noise import EpisodeRef, EpisodeStreams, scaled
from shared.messages import CheckpointAnnouncement, Observation
from shared.service import Service, ServiceConfig, option

log = logging.getLogger("skillshot.serving")


@dataclasses.dataclass(frozen=True)
class ModelServerConfig(ServiceConfig):
    """A model server: which checkpoint to serve, how to batch, where reloads are announced."""

    checkpoint: str = option("", "checkpoint directory to load at start (empty: wait for an announcement)")
    model: str = option("", "model name whose announcements trigger a hot reload, e.g. policy/stack3 "
                            "(empty: the server's default for its task)")
    max_batch: int = option(8, "most requests run in one forward pass (those waiting while one runs join the next)")
    torch_threads: int = option(1, "torch intra-op threads for inference")
    # With several robots the batches vary in size, and so does a row's float rounding: padding makes
    # a request's result independent of the others' (services/serving/noise.py). The improve pipeline and
    # `skillshot up --robots N` set it with max_batch N (shared.services.model_server_args).
    fixed_batch: bool = option(False, "run every batch at max_batch rows (padded), so a request's result does "
                                      "not depend on what shares its batch")
    request_timeout_s: float = option(30.0, "longest a request may wait for its batch")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.max_batch < 1 or self.torch_threads < 1:
            raise ValueError("max_batch and torch_threads must be >= 1")


# Stack-3's initial policies (400 demos, three training seeds, N = 30, docs/results/README.md "Sampling
# temperature"): unaided success 0.10 / 0.23 / 0.23 at 1, 0.23 / 0.27 / 0.37 at 0.5, 0.30 / 0.33 / 0.43 at 0.3,
# 0.37 / 0.33 / 0.40 at 0: the standard-normal draw scatters a BC policy's grasps and placements.
@dataclasses.dataclass(frozen=True)
class ChunkServerConfig(ModelServerConfig):
    """A server of action chunks (task policy, skills): also how widely it samples."""

    noise_scale: float = option(1.0, "std of the initial noise drawn for a request that brings none (1: the "
                                     "standard normal the model was trained from; below 1 samples nearer the "
                                     "model's typical chunk, 0 deterministically); a request's own noise is used as given")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.noise_scale <= 1.0:
            raise ValueError(f"noise_scale must be in [0, 1], got {self.noise_scale}")


def _import_learning() -> None:
    import services.learning  # noqa: F401 - torch and the model code, ahead of the first load


class ModelNotReady(RuntimeError):
    """No checkpoint is loaded yet (none given at start and none announced)."""


class ModelSlot:
    """The model being served; swapped atomically when a reload finishes."""

    def __init__(self, kind: str, torch_threads: int = 1):
        self.kind, self.torch_threads = kind, torch_threads
        self._current: tuple[Any, str] | None = None
        self._lock = threading.Lock()
        self._loading = threading.Lock()
        self.reloads = 0

    def get(self) -> tuple[Any, str]:
        current = self._current
        if current is None:
            raise ModelNotReady(f"no {self.kind} checkpoint loaded yet: start with --checkpoint or announce one")
        return current

    @property
    def checkpoint_id(self) -> str | None:
        return None if self._current is None else self._current[1]

    def load(self, path: str) -> str:
        import torch

        from services.learning import load_checkpoint

        torch.set_num_threads(self.torch_threads)
        with self._loading:  # one load at a time; requests keep using the current model meanwhile
            model = load_checkpoint(path, kind=self.kind)
            model.eval()
            checkpoint_id = model.checkpoint_id or path
            with self._lock:
                self._current = (model, checkpoint_id)
                self.reloads += 1
        log.info("serving %s checkpoint %s", self.kind, checkpoint_id)
        return checkpoint_id


class RecentLatencies:
    """How long the last ``size`` requests spent in the model (waiting for their batch, then its
    forward pass): what a caller's latency is made of besides the bus, so the two can be told apart."""

    def __init__(self, size: int = 512):
        self._ms: deque[float] = deque(maxlen=size)  # append and copy are atomic: no lock

    def add(self, seconds: float) -> None:
        self._ms.append(seconds * 1e3)

    def summary(self) -> dict[str, Any]:
        recent = np.array(list(self._ms))
        if recent.size == 0:
            return {"requests": 0}
        p50, p99 = np.percentile(recent, [50, 99])
        return {"requests": int(recent.size), "p50_ms": round(float(p50), 4), "p99_ms": round(float(p99), 4)}


class ModelService(Service):
    """Base of the model servers. Subclasses set ``kind``, ``default_model()`` and ``serve_keys()``."""

    kind: str
    config: ModelServerConfig

    def default_model(self) -> str:
        raise NotImplementedError

    def run_batch(self, items: list[Any]) -> list[Any]:
        raise NotImplementedError

    def serve_keys(self) -> None:
        raise NotImplementedError

    def setup(self) -> None:
        self.slot = ModelSlot(self.kind, self.config.torch_threads)
        if self.config.checkpoint:
            self.slot.load(self.config.checkpoint)
        else:
            # Nothing to serve until a checkpoint is announced: go live at once and import torch
            # (~2.5 s of CPU, three model servers starting beside the rest of a stack on two cores)
            # in the background, so the first reload does not wait for it either.
            threading.Thread(target=_import_learning, name=f"{self.kind}-import", daemon=True).start()
        self.batcher = Batcher(self.run_batch, self.config.max_batch, name=f"{self.kind}-batcher",
                               pad=self.config.fixed_batch)
        self._noise: tuple[str, EpisodeStreams] | None = None  # the streams of the checkpoint last asked
        self._noise_lock = threading.Lock()
        self.model_latency = RecentLatencies()
        # handlers wait for their batch: they must not sit on Zenoh's receive thread
        self.handlers = ThreadPoolExecutor(max_workers=max(4, 2 * self.config.max_batch),
                                           thread_name_prefix=f"{self.kind}-request")
        self.reloader = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{self.kind}-reload")
        self.serve_keys()
        model_name = self.config.model or self.default_model()
        self.bus.follow_latched(self.bus.keys.checkpoint(model_name), CheckpointAnnouncement, self._announced)

    def _announced(self, announcement: CheckpointAnnouncement) -> None:
        if announcement.checkpoint_id == self.slot.checkpoint_id:
            return
        log.info("checkpoint %s announced: reloading", announcement.checkpoint_id)
        self.reloader.submit(self._reload, announcement.path)

    def _reload(self, path: str) -> None:
        try:
            self.slot.load(path)
        except Exception:  # a bad checkpoint must not take the server down: keep serving the old one
            log.exception("reload from %s failed; still serving %s", path, self.slot.checkpoint_id)

    def noise(self, observation: Observation, model: Any, checkpoint: str, scale: float = 1.0) -> np.ndarray:
        """Initial noise for a request about ``observation`` that brings none: the next draw of its episode's
        stream (services/serving/noise.py) for ``checkpoint``, shaped as ``model`` takes it, times ``scale``. A
        reload starts the streams afresh, seeded by the new model's ``noise_seed``."""
        with self._noise_lock:
            if self._noise is None or self._noise[0] != checkpoint:
                self._noise = (checkpoint, EpisodeStreams(model.config.noise_seed))
            streams = self._noise[1]
        return scaled(streams.normal(EpisodeRef.of(observation), model.noise_shape), scale)

    def submit(self, item: Any) -> Any:
        started = time.perf_counter()
        result = self.batcher.submit(item, timeout=self.config.request_timeout_s)
        self.model_latency.add(time.perf_counter() - started)
        return result

    def describe(self) -> dict[str, Any]:
        info: dict[str, Any] = {"kind": self.kind, "checkpoint": self.slot.checkpoint_id,
                                "noise_scale": getattr(self.config, "noise_scale", 1.0),
                                "reloads": self.slot.reloads, "mean_batch": round(self.batcher.mean_batch, 2),
                                "model_latency": self.model_latency.summary()}
        if self.slot.checkpoint_id is not None:
            model, _ = self.slot.get()
            info["spec"] = model.spec.to_dict()
        return info

    def close(self) -> None:
        self.batcher.close()
        self.handlers.shutdown(wait=False, cancel_futures=True)
        self.reloader.shutdown(wait=False, cancel_futures=True)
