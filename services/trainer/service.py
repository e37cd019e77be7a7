"""The trainer service: ``train`` requests over the bus; each new checkpoint announced on a latched key.

Request: ``Command(name="train", args=TrainJob.to_dict())`` at ``srv/trainer/<instance>/train``;
reply: ``Reply(data={checkpoint_id, path, step, losses, samples_per_second})``. Jobs run one
at a time on a worker thread (never on Zenoh's receive thread); a client waits with its own
timeout. When the job names ``announce`` (e.g. ``policy/stack3``), the checkpoint is announced
at ``checkpoint/<announce>``: the servers following that key hot-reload it, and a server that
starts later still finds it (latched).
"""

from __future__ import annotations

import dataclasses
import logging
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from services.trainer.jobs import TrainJob, run
from shared.messages import CheckpointAnnouncement, Command, Reply
from shared.service import Service, ServiceConfig, option

log = logging.getLogger("skillshot.trainer")


@dataclasses.dataclass(frozen=True)
class TrainerConfig(ServiceConfig):
    """Trains on request; announces checkpoints."""

    torch_threads: int = option(2, "default torch threads for a job that does not set train.num_threads")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.torch_threads < 1:
            raise ValueError(f"torch_threads must be >= 1, got {self.torch_threads}")


class TrainerService(Service):
    role = "trainer"
    config: TrainerConfig

    def setup(self) -> None:
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trainer")
        self.announcers: dict[str, Any] = {}
        self.jobs_done = 0
        self.last: dict[str, Any] = {}
        self.bus.serve(self.bus.keys.service_op(self.role, self.config.instance, "train"), self.train, Command,
                       self.role, executor=self.worker)

    def train(self, command: Command) -> Reply:
        job = TrainJob.from_dict(command.args)
        if "num_threads" not in job.train:
            job = dataclasses.replace(job, train={**job.train, "num_threads": self.config.torch_threads,
                                                  "progress": False})
        log.info("training %s on %s", job.kind, [p.path for p in job.data])
        result = run(job)
        meta = result.model.checkpoint_meta or {}
        data = {"checkpoint_id": result.checkpoint_id, "path": str(result.checkpoint_path),
                "step": int(meta.get("step", 0)), "losses": [[int(s), float(v)] for s, v in result.losses],
                "samples_per_second": float(result.samples_per_second)}
        if job.announce:
            if job.announce not in self.announcers:
                self.announcers[job.announce] = self.bus.latched_publisher(self.bus.keys.checkpoint(job.announce))
            self.announcers[job.announce].put(CheckpointAnnouncement(
                model=job.announce, checkpoint_id=result.checkpoint_id, path=str(result.checkpoint_path),
                step=data["step"], parent=result.model.parent_checkpoint_id,
                metrics={"final_loss": data["losses"][-1][1] if data["losses"] else None}))
        self.jobs_done += 1
        self.last = data
        return Reply(data=data)

    def describe(self) -> dict[str, Any]:
        return {"jobs_done": self.jobs_done, "last": {k: v for k, v in self.last.items() if k != "losses"}}

    def close(self) -> None:
        self.worker.shutdown(wait=False, cancel_futures=True)
