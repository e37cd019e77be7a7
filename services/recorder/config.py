"""Settings of the recorder."""

from __future__ import annotations

import dataclasses

from shared.service import ServiceConfig, option

RERUN_MODES = ("off", "file", "connect")


@dataclasses.dataclass(frozen=True)
class RecorderConfig(ServiceConfig):
    """Records every robot's episodes of a run to LeRobot v3 datasets (and optionally to Rerun)."""

    root: str = option("data/datasets", "directory for datasets: <root>/<run>/<dataset>/<robot>/")
    queue_capacity: int = option(8192, "frames/events buffered between the bus and the writer thread")
    end_timeout_s: float = option(5.0, "seconds to wait for an ended episode's last frames before "
                                       "committing it marked incomplete")
    fps: int = option(10, "frames per second stored in the dataset (the robots' control rate)")
    lossless: bool = option(False, "encode camera video losslessly (bit-exact, larger files)")
    rerun: str = option("off", "Rerun logging of committed episodes: off, file (<root>/<run>/<dataset>.rrd) "
                               "or connect (stream to --rerun-url)")
    rerun_url: str = option("rerun+http://127.0.0.1:9876/proxy", "viewer address for --rerun connect")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.queue_capacity < 16:
            raise ValueError(f"queue_capacity must be >= 16, got {self.queue_capacity}")
        if self.end_timeout_s <= 0:
            raise ValueError(f"end_timeout_s must be positive, got {self.end_timeout_s}")
        if not 1 <= self.fps <= 1000:
            raise ValueError(f"fps must be within 1-1000, got {self.fps}")
        if self.rerun not in RERUN_MODES:
            raise ValueError(f"rerun {self.rerun!r} must be one of {RERUN_MODES}")
