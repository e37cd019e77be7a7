"""Settings of one simulated robot."""

from __future__ import annotations

import dataclasses

from shared.service import ServiceConfig, option

SIM_MODES = ("lockstep", "realtime")


@dataclasses.dataclass(frozen=True)
class SimConfig(ServiceConfig):
    """A simulated robot: one task scene, stepped on request (lock-step) or by a clock (real-time)."""

    instance: str = option("r0", "robot id: names this robot's keys (skillshot/<run>/robot/<id>/...)")
    task: str = option("stack3", "task scene to load (see sim.registry.TASKS)")
    sim_mode: str = option("lockstep", "'lockstep': step requests drive the sim as fast as it goes; "
                                       "'realtime': a fixed-rate clock applies actions from the action key")
    control_hz: float = option(10.0, "control rate in Hz (10-20)")
    cameras: tuple[str, ...] = option(("front", "wrist"), "cameras to render; empty for state-only")
    resolution: int = option(96, "camera image height and width in pixels")
    seed: int = option(0, "seed of the first reset")
    hold_after_s: float = option(0.5, "real-time mode: seconds without actions before holding position")
    publish_frames: bool = option(True, "publish every executed (observation, action) frame for the recorder")

    def __post_init__(self) -> None:
        super().__post_init__()
        from sim.registry import TASKS  # the registry is cheap; MuJoCo loads only when the env is built

        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; registered: {sorted(TASKS)}")
        if self.sim_mode not in SIM_MODES:
            raise ValueError(f"sim_mode {self.sim_mode!r} must be one of {SIM_MODES}")
        if not 10.0 <= self.control_hz <= 20.0:
            raise ValueError(f"control_hz must be within 10-20 Hz, got {self.control_hz}")
        if not 16 <= self.resolution <= 512:
            raise ValueError(f"resolution must be within 16-512 pixels, got {self.resolution}")
        if self.hold_after_s <= 0:
            raise ValueError(f"hold_after_s must be positive, got {self.hold_after_s}")
