"""Run experts in an ``Env``: full-task demonstrations and per-stage skill demonstrations.

Both call ``on_frame(obs, action, stage_index)`` for every executed control step -- the
observation the action was chosen from, then the action -- so a caller can record an episode
without knowing how the expert works.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from sim.env import Env
from sim.experts.compose import TaskExpert, make_stage_expert
from sim.experts.perturb import make_stage_start

FrameCallback = Callable[[dict[str, Any], np.ndarray, int], None]
SKILL_STEP_LIMIT = 150  # control steps a skill demo may take (the paper's M = 100, plus slack)
SETTLE_STEPS_AFTER_SUCCESS = 2  # keep recording a moment after success so the outcome is visible
# A skill demo records this many steps of its expert after the stage is done (it finishes its motion and stays):
# the shooter keeps a skill in control until the critic is satisfied, and a skill that never saw its finished
# state re-does or undoes it.
SKILL_HOLD_STEPS = 24
NOISE_HOLD_STEPS = 8  # one disturbance offset is held this long (a drift the expert must correct, not jitter)


def _outcome(env, start_step: int, **extra: Any) -> dict[str, Any]:
    state = env.privileged_state()
    events = [e for e in state["failure_events"] if e["step"] > start_step]
    return {"success": bool(state["success"]), "progress": float(state["progress"]),
            "progress_count": state["progress_count"], "steps": env.step_count - start_step,
            "failure_events": events, **extra}


def run_task_demo(env, seed: int, on_frame: FrameCallback | None = None) -> dict[str, Any]:
    """Full-task expert demonstration from ``env.reset(seed=seed)`` until success or the time limit."""
    obs, _ = env.reset(seed=seed)
    expert = TaskExpert.for_env(env, np.random.default_rng([seed, 0xDE40]))
    settle = 0
    while env.step_count < env.max_steps and settle <= SETTLE_STEPS_AFTER_SUCCESS:
        action = expert.act()
        stage = env.monitor.stage_index
        if on_frame is not None:
            on_frame(obs, action, stage)
        obs, _, terminated, _, _ = env.step(action)
        settle += int(terminated)
    return _outcome(env, 0, seed=seed)


def disturbed(action: np.ndarray, offset: np.ndarray, env) -> np.ndarray:
    """The action with ``offset`` added to its position target, clipped to the action space."""
    executed = np.array(action, np.float32, copy=True)
    executed[:3] += offset
    return np.clip(executed, env.action_space.low, env.action_space.high)


def run_skill_demo(
    env, stage_index: int, seed: int, fault: str | None = None, on_frame: FrameCallback | None = None,
    step_limit: int = SKILL_STEP_LIMIT, action_noise_m: float = 0.0, hold_steps: int = SKILL_HOLD_STEPS,
) -> dict[str, Any]:
    """Stage expert from a perturbed/failure start (``make_stage_start``) until its stage is done.

    ``action_noise_m`` > 0 disturbs the demonstration DART-style (Laskey et al., 2017): every
    ``NOISE_HOLD_STEPS`` steps a fresh Gaussian offset (this std, metres, per axis) is added to the
    executed position target, while ``on_frame`` records the expert's own action. The skill then
    learns how the expert corrects drift off its nominal path, the states a learned skill itself
    drifts into. ``success`` in the outcome is the stage's own predicate at the end (the primitive's
    success). A demo whose stage got done goes on for ``hold_steps`` more frames of the expert.
    """
    if action_noise_m < 0:
        raise ValueError(f"action_noise_m must be >= 0, got {action_noise_m}")
    with env.cameras_off():
        start = make_stage_start(env, stage_index, seed, fault)
    start_step = env.step_count
    expert = make_stage_expert(env.task, stage_index, np.random.default_rng([seed, stage_index, 0x5C1]))
    noise_rng = np.random.default_rng([seed, stage_index, 0xDA27])
    offset = np.zeros(3, np.float32)
    obs = env.observation()
    for k in range(step_limit):
        if expert.done():
            break
        action = expert.act()
        if on_frame is not None:
            on_frame(obs, action, stage_index)
        if action_noise_m > 0 and k % NOISE_HOLD_STEPS == 0:
            offset = noise_rng.normal(0.0, action_noise_m, 3).astype(np.float32)
        obs, _, _, _, _ = env.step(disturbed(action, offset, env) if action_noise_m > 0 else action)
    if expert.done():
        for _ in range(hold_steps):  # the demonstrator finishes its motion (a pick's lift) and stays
            action = expert.act()
            if on_frame is not None:
                on_frame(obs, action, stage_index)
            obs, _, _, _, _ = env.step(action)
    out = _outcome(env, start_step, seed=seed, stage=env.task.stages[stage_index].name, **start)
    out["task_success"] = out["success"]
    out["success"] = bool(env.monitor.predicates[stage_index])
    return out


def expert_failures(task, seeds: Iterable[int], stage: int | None = None) -> list[int]:
    """Seeds where the expert fails: the full-task demo (``stage`` None) or that stage's skill demo
    from a perturbed start. ``task`` is a registry name or a ``Task``; rendering is off."""
    env = Env(task, cameras=())
    try:
        return [seed for seed in seeds
                if not (run_task_demo(env, seed) if stage is None else run_skill_demo(env, stage, seed))["success"]]
    finally:
        env.close()


def expert_success_rate(task, seeds: Iterable[int], stage: int | None = None) -> float:
    """Fraction of ``seeds`` where the expert succeeds (see ``expert_failures``)."""
    seeds = list(seeds)
    return 1.0 - len(expert_failures(task, seeds, stage)) / len(seeds)
