"""Scripted experts: full-task demos and per-primitive skill demos from perturbed/failure starts.

The default suite runs a few seeds; the >= 95 % over 100 seeds checks are marked slow
(``pytest -m slow tests/sim``).
"""

from __future__ import annotations

import pytest

from sim.env import Env
from sim.experts.perturb import FAULTS
from sim.experts.rollout import expert_success_rate, run_skill_demo, run_task_demo
from sim.registry import TASKS

FAST_TASK_SEEDS = 10
FAST_SKILL_SEEDS = 4
SLOW_SEEDS = 100
TARGET_RATE = 0.95
STAGES = [(task, i) for task, cls in sorted(TASKS.items()) for i in range(len(cls.stages))]


@pytest.mark.parametrize("task", sorted(TASKS))
def test_full_task_expert_succeeds(task):
    assert expert_success_rate(task, range(FAST_TASK_SEEDS)) >= 0.9


@pytest.mark.parametrize(("task", "stage"), STAGES)
def test_stage_expert_recovers_from_perturbed_starts(task, stage):
    assert expert_success_rate(task, range(1000, 1000 + FAST_SKILL_SEEDS), stage) >= 0.75


@pytest.mark.parametrize("fault", FAULTS)
def test_every_fault_kind_leaves_a_stage_to_redo(fault):
    env = Env("stack3", cameras=())
    out = run_skill_demo(env, 1, seed=11, fault=fault)
    assert out["fault"] == fault and not out["stage_done"] and out["success"]


def test_task_demo_is_reproducible():
    env = Env("stack3", cameras=())
    first, second = run_task_demo(env, 4), run_task_demo(env, 4)
    assert first == second


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(TASKS))
def test_full_task_expert_95_percent(task):
    rate = expert_success_rate(task, range(SLOW_SEEDS))
    print(f"{task}: full-task expert success {rate:.2f} (N={SLOW_SEEDS})")
    assert rate >= TARGET_RATE


@pytest.mark.slow
@pytest.mark.parametrize(("task", "stage"), STAGES)
def test_stage_expert_95_percent_from_perturbed_starts(task, stage):
    rate = expert_success_rate(task, range(SLOW_SEEDS), stage)
    print(f"{task} stage {stage}: skill success {rate:.2f} (N={SLOW_SEEDS})")
    assert rate >= TARGET_RATE


def test_demonstrators_vary_like_people():
    """Same scene, different demonstrator seeds: different speed, path and duration."""
    import numpy as np

    from sim.experts.compose import TaskExpert

    env = Env("stack3", cameras=())
    lengths, paths = [], []
    for demo_seed in (1, 2):
        env.reset(seed=0)
        expert = TaskExpert.for_env(env, np.random.default_rng(demo_seed))
        actions = []
        while not env.monitor.success and env.step_count < env.max_steps:
            actions.append(expert.act())
            env.step(actions[-1])
        lengths.append(len(actions))
        paths.append(np.array(actions))
        assert env.monitor.success
    n = min(lengths)
    assert lengths[0] != lengths[1] or not np.allclose(paths[0][:n], paths[1][:n])


def test_letting_go_of_the_handle_leaves_a_half_open_drawer():
    env = Env("drawer", cameras=())
    from sim.experts.perturb import make_stage_start

    info = make_stage_start(env, 0, seed=2, fault="early_release")
    assert info["fault"] == "early_release" and not info["stage_done"]
    assert not env.physics.is_grasped(env.task.group["handle"])


def test_a_push_cannot_be_released_so_it_is_aborted():
    from sim.experts.perturb import make_stage_start

    info = make_stage_start(Env("drawer", cameras=()), 2, seed=2, fault="early_release")
    assert info["fault"] == "abort"
