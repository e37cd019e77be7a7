"""Requests and libraries shared by the judge tests."""

from __future__ import annotations

import numpy as np

from shared.messages import JudgeRequest, SkillDescription
from sim.tasks.stack3 import Stack3

STACK3_STAGES = tuple(stage.name for stage in Stack3.stages)
PRIMITIVE_SKILLS = (
    SkillDescription(name="pick", description="grasp the named cube from above and lift it clear of the table"),
    SkillDescription(name="place", description="carry the held cube over the named support and set it down on top"),
)


def camera_images(seed: int = 0, size: int = 32) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {name: rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for name in ("front", "wrist")}


def stack3_request(question: str, robot_id: str = "r0", stage: int | None = None, skill: str | None = None,
                   cameras: dict[str, np.ndarray] | None = None,
                   skills: tuple[SkillDescription, ...] = PRIMITIVE_SKILLS) -> JudgeRequest:
    return JudgeRequest(question=question, robot_id=robot_id, instruction=Stack3.instruction, stages=STACK3_STAGES,
                        skills=skills, cameras=camera_images() if cameras is None else cameras, stage=stage,
                        skill=skill)
