"""Every registered task resets, steps and renders with the right shapes and finite values."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim.env import Env
from sim.registry import TASKS, make_task
from sim.spec import PROPRIO_DIM


@pytest.mark.parametrize("task", sorted(TASKS))
def test_reset_step_render(task):
    env = Env(task, resolution=(48, 64))
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    for _ in range(3):
        action = env.hold_action()
        action[:3] += rng.uniform(-0.02, 0.02, 3).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
    assert set(obs["cameras"]) == {"front", "wrist"}
    for image in obs["cameras"].values():
        assert image.shape == (48, 64, 3) and image.dtype == np.uint8
        assert image.std() > 1.0  # not a blank frame
    proprio, objects = obs["state"]["proprio"], obs["state"]["objects"]
    assert proprio.shape == (PROPRIO_DIM,) and objects.shape == (env.task.objects_dim,)
    assert np.isfinite(proprio).all() and np.isfinite(objects).all()
    assert env.observation_space.contains(obs)
    assert isinstance(reward, float) and not terminated and not truncated
    env.close()


def test_rendering_off_gives_empty_cameras(state_env):
    obs, _ = state_env.reset(seed=1)
    assert obs["cameras"] == {}
    assert state_env.observation_space.contains(obs)


def test_task_contract(state_env):
    task = state_env.task
    assert task.instruction and task.time_limit_s > 0
    names = [s.name for s in task.stages]
    assert len(set(names)) == len(names)
    for stage in task.stages:
        assert stage.primitive and stage.description
    assert set(task.skill_objects) <= set(names)
    for objects in task.skill_objects.values():  # each a prefix of its features in the layout
        assert objects and all(any(n.startswith(f"{o}_") for n in task.objects_names) for o in objects)
    state = state_env.privileged_state()
    assert state["stage_predicates"] == [False] * len(task.stages)
    assert state["stage_index"] == 0 and state["progress"] == 0.0 and not state["success"]


@pytest.mark.parametrize("task", sorted(TASKS))
def test_gymnasium_env_checker_passes(task):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # advice about unbounded / non-normalised boxes, by design
        check_env(Env(task, resolution=16), skip_render_check=True)


def test_registry_rejects_unknown_task():
    with pytest.raises(ValueError, match="unknown task"):
        make_task("nope")


def test_control_rate_is_configurable():
    env = Env("stack3", cameras=(), control_hz=20)
    assert abs(env.control_dt - 0.05) < 1e-9 and env.physics.model.opt.timestep <= 0.002
    with pytest.raises(ValueError, match="control_hz"):
        Env("stack3", cameras=(), control_hz=100)
