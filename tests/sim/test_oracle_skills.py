"""The scripted experts as a skill library: chunks leave the sim untouched and replay the expert exactly."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.experts.compose import make_stage_expert
from sim.experts.oracle import ExpertSkills

HORIZON = 16


@pytest.fixture
def env():
    env = Env("drawer", cameras=())
    yield env
    env.close()


def test_a_chunk_leaves_the_sim_where_it_was(env) -> None:
    env.reset(seed=3)
    before = env.snapshot()
    chunk = ExpertSkills(env, HORIZON).sample("open_drawer", env.observation())
    after = env.snapshot()
    assert chunk.shape == (HORIZON, 7) and chunk.dtype == np.float32
    assert after["step_count"] == before["step_count"]
    for key in ("qpos", "qvel", "mocap_pos"):
        np.testing.assert_array_equal(after["physics"][key], before["physics"][key])


def test_executed_chunks_are_the_experts_own_actions(env) -> None:
    """Chunks executed 4 actions at a time follow the expert acting step by step from the same state."""
    env.reset(seed=5)
    start = env.snapshot()
    expert = make_stage_expert(env.task, 0, np.random.default_rng(7))
    direct = []
    for _ in range(40):
        direct.append(np.clip(expert.act(), env.action_space.low, env.action_space.high))
        env.step(direct[-1])
    reached_directly = env.snapshot()["physics"]["qpos"]
    env.restore(start)
    skills = ExpertSkills(env, HORIZON, seed=7)
    executed = []
    while len(executed) < 40:
        for action in skills.sample("open_drawer", env.observation())[:4]:
            executed.append(action)
            env.step(action)
    np.testing.assert_allclose(np.array(executed), np.array(direct, np.float32), atol=1e-6)
    np.testing.assert_allclose(env.snapshot()["physics"]["qpos"], reached_directly, atol=1e-9)


def test_a_new_trial_starts_a_fresh_expert_and_unknown_skills_are_named(env) -> None:
    env.reset(seed=1)
    skills = ExpertSkills(env, HORIZON)
    assert set(skills.descriptions()) == {s.name for s in env.task.stages}
    skills.sample("open_drawer", env.observation())
    env.step(env.hold_action())
    skills.start_trial()
    env.step(env.hold_action())  # a fresh expert does not count the steps since the last chunk
    assert skills.sample("place_tape", env.observation()).shape == (HORIZON, 7)
    with pytest.raises(ValueError, match="no stage 'fly'"):
        skills.sample("fly", env.observation())
    with pytest.raises(RuntimeError, match="actions ran since the last chunk"):
        for _ in range(HORIZON + 1):
            env.step(env.hold_action())
        skills.sample("place_tape", env.observation())
