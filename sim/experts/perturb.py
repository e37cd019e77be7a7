"""Perturbed and failure start states for per-stage skill demonstrations.

``make_stage_start(env, stage_index, seed)`` plays the full-task expert from the seeded initial
state until ``stage_index`` is the current stage, then injects one fault so the state looks like
what a failing policy leaves behind:

* ``displace`` -- the gripper wanders to a random pose with a random opening (a policy that lost
  track of the task),
* ``offset`` -- the stage's expert runs with a constant 1.5-3 cm aiming error (half-grasped or
  pushed-over objects, a handle grasped off-centre),
* ``early_release`` -- the stage's expert runs, then the gripper opens at a random moment once the
  object is held (a dropped cube or tape, a handle let go mid-pull); for a primitive that holds
  nothing (pushing a drawer shut) it degrades to ``abort``,
* ``abort`` -- the stage's expert stops part-way (a half-open drawer, a cube held in mid-air),
* ``handover`` -- no fault: the previous stage has just been achieved and the gripper is where it
  achieved it (fingers still around the cube just placed). This is where a task policy hands over
  when the value model triggers right after a stage, and the other faults all move the gripper
  away from it before the demonstration starts recording.

The fault is rerolled (up to ``MAX_ATTEMPTS``) unless it leaves ``stage_index`` as the stage to
repair: the stage undone and every earlier stage still achieved (a fault that closes the drawer
before ``place_tape`` makes an ``open_drawer`` start, not a ``place_tape`` one). All randomness
comes from ``seed``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.experts.compose import TaskExpert, make_stage_expert
from sim.geometry import wrap_angle
from sim.monitor import leading_true
from sim.spec import MAX_WIDTH

FAULTS = ("displace", "offset", "early_release", "abort", "handover")
MAX_ATTEMPTS = 6
MAX_FAULT_STEPS = 60
REACH_ATTEMPTS = 4  # demonstrators tried for reaching the stage
REACH_STAGE_STEP_FACTOR = 1.0  # fraction of the episode limit the full-task expert gets to reach the stage


def reach_stage(env, stage_index: int, rng: np.random.Generator) -> bool:
    """Run the full-task expert until ``stage_index`` is the current stage; False if it never got there."""
    expert = TaskExpert.for_env(env, rng)
    for _ in range(int(env.max_steps * REACH_STAGE_STEP_FACTOR)):
        if env.monitor.stage_index >= stage_index:
            return env.monitor.stage_index == stage_index
        env.step(expert.act())
    return False


def inject_fault(env, stage_index: int, fault: str, rng: np.random.Generator) -> tuple[str, int]:
    """Apply ``fault`` from the current state; returns (the fault actually applied, control steps)."""
    task = env.task
    if fault == "handover":
        return fault, 0
    if fault == "displace":
        steps = int(rng.integers(8, 25))
        goal = np.concatenate([
            rng.uniform([-0.2, -0.2, 0.04], [0.2, 0.2, 0.22]), [0.0, 0.0, wrap_angle(rng.uniform(-1.5, 1.5))],
            [rng.uniform(0.0, MAX_WIDTH)],
        ]).astype(np.float32)
        for _ in range(steps):
            env.step(goal)
        return fault, steps
    expert = make_stage_expert(task, stage_index, rng)
    steps = int(rng.integers(5, MAX_FAULT_STEPS))
    angle = rng.uniform(0.0, 2 * np.pi)
    offset = rng.uniform(0.015, 0.03) * np.array([np.cos(angle), np.sin(angle), 0.0])
    held = task.stages[stage_index].held_group
    if fault == "early_release" and not held:
        fault = "abort"  # a primitive that holds nothing (pushing) can only be interrupted
    target_group = task.group.get(held, -1)
    held_steps, release_after = 0, int(rng.integers(1, 12))
    for k in range(MAX_FAULT_STEPS + 40):
        action = expert.act()
        if fault == "offset":
            action[:3] += offset.astype(np.float32)
        elif fault == "early_release":
            held_steps += int(task.physics.is_grasped(target_group))
            if held_steps >= release_after:
                action[6] = MAX_WIDTH
                for _ in range(int(rng.integers(3, 8))):  # let it fall
                    env.step(np.clip(action, env.action_space.low, env.action_space.high))
                return fault, k + 1
        env.step(np.clip(action, env.action_space.low, env.action_space.high))
        if fault != "early_release" and k + 1 >= steps:
            return fault, k + 1
    return fault, MAX_FAULT_STEPS + 40


def make_stage_start(env, stage_index: int, seed: int, fault: str | None = None) -> dict[str, Any]:
    """Leave ``env`` in a perturbed/failure state from which ``stages[stage_index]`` must be redone.

    Returns ``{"fault", "fault_steps", "attempts", "stage_done", "earlier_stages_hold"}``; the last
    attempt is kept even if unusable, which the two flags then show.
    """
    if not 0 <= stage_index < len(env.task.stages):
        raise ValueError(f"stage_index {stage_index} out of range for {env.task.name}")
    if fault is not None and fault not in FAULTS:
        raise ValueError(f"unknown fault {fault!r}; known: {list(FAULTS)}")
    rng = np.random.default_rng([seed, stage_index, 0x5EED])
    # a demonstrator may jump past the stage (a Sweeping stroke that sweeps two blocks in at once):
    # then another one (the rng has moved on) plays the same scene again
    for _ in range(REACH_ATTEMPTS):
        env.reset(seed=seed)
        if reach_stage(env, stage_index, rng):
            break
    else:
        raise RuntimeError(f"expert did not reach stage {stage_index} of {env.task.name} from seed {seed}")
    start = env.snapshot()
    for attempt in range(1, MAX_ATTEMPTS + 1):
        chosen, steps = inject_fault(env, stage_index, fault or str(rng.choice(FAULTS)), rng)
        # usable: this stage needs redoing and the earlier ones still hold (else it is another stage's repair)
        if env.monitor.stage_index == stage_index or attempt == MAX_ATTEMPTS:
            break
        env.restore(start)
    done = bool(env.monitor.predicates[stage_index])
    return {"fault": chosen, "fault_steps": steps, "attempts": attempt, "stage_done": done,
            "earlier_stages_hold": leading_true(env.monitor.predicates) >= stage_index}
