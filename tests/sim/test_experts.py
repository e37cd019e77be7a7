"""Scripted experts: full-task demos and per-primitive skill demos from perturbed/failure starts.

The default suite runs a few seeds; the >= 95 % over 100 seeds checks are marked slow
(``pytest -m slow tests/sim``).
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.experts.compose import make_stage_expert
from sim.experts.perturb import FAULTS
from sim.experts.rollout import expert_success_rate, run_skill_demo, run_task_demo
from sim.registry import TASKS
from sim.spec import MAX_WIDTH

FAST_TASK_SEEDS = 10
FAST_SKILL_SEEDS = 4
SLOW_SEEDS = 100
# 100 Coffee demos take 5-8 min on a busy 2-core machine, past the suite's 300 s default
SLOW_TIMEOUT_S = 1800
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


def test_a_skill_demo_goes_on_past_its_stage_and_keeps_it():
    env = Env("stack3", cameras=())
    counts = {}
    for hold in (0, 12):
        frames: list = []
        out = run_skill_demo(env, 0, seed=5, fault="handover", hold_steps=hold,
                             on_frame=lambda obs, a, _s, into=frames: into.append(obs["state"]["proprio"][2]))
        assert out["success"], "the pick must still be achieved after the extra steps"
        counts[hold] = frames
    assert len(counts[12]) == len(counts[0]) + 12
    assert counts[12][-1] >= counts[0][-1] - 0.005, "the pick sagged after its stage was done"


def test_disturbed_skill_demo_records_the_experts_actions_not_the_executed_ones():
    env = Env("stack3", cameras=())
    recorded, executed, step = [], [], env.step

    def spy(action):
        executed.append(np.array(action, np.float32))
        return step(action)

    env.step = spy
    out = run_skill_demo(env, 0, seed=3, fault="displace", on_frame=lambda obs, a, _s: recorded.append(a.copy()),
                         action_noise_m=0.01)
    env.step = step
    assert out["success"]
    skill_steps = executed[-len(recorded):]  # the fault's own steps come first
    offsets = np.array([e[:3] - r[:3] for e, r in zip(skill_steps, recorded, strict=True)])
    assert np.abs(offsets).max() > 0.005, "the executed targets were not disturbed"
    assert np.allclose([e[3:] for e in skill_steps], [r[3:] for r in recorded]), "only the position is disturbed"
    again: list = []
    run_skill_demo(env, 0, seed=3, fault="displace", on_frame=lambda obs, a, _s: again.append(a.copy()),
                   action_noise_m=0.01)
    assert len(again) == len(recorded) and all((a == b).all() for a, b in zip(again, recorded, strict=True))
    with pytest.raises(ValueError, match="action_noise_m"):
        run_skill_demo(env, 0, seed=3, action_noise_m=-0.01)


def test_task_demo_is_reproducible():
    env = Env("stack3", cameras=())
    first, second = run_task_demo(env, 4), run_task_demo(env, 4)
    assert first == second


@pytest.mark.slow
@pytest.mark.timeout(SLOW_TIMEOUT_S)
@pytest.mark.parametrize("task", sorted(TASKS))
def test_full_task_expert_95_percent(task):
    rate = expert_success_rate(task, range(SLOW_SEEDS))
    print(f"{task}: full-task expert success {rate:.2f} (N={SLOW_SEEDS})")
    assert rate >= TARGET_RATE


@pytest.mark.slow
@pytest.mark.timeout(SLOW_TIMEOUT_S)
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


@pytest.mark.parametrize(("beside", "rises"), [(0.0, False), (0.03, True)])
def test_a_fresh_pick_right_over_its_cube_goes_straight_down(beside, rises):
    # Rising first would make "open, over the cube" mean "up" at a start and "down" mid-descent.
    env = Env("stack3", cameras=())
    env.reset(seed=0)
    red = env.task.object_position("red")
    action = env.hold_action()
    action[:3] = red + np.array([beside, 0.0, 0.07])
    action[3:6] = (0.0, 0.0, env.task.grasp_yaw("red", 0.0))
    action[6] = MAX_WIDTH
    for _ in range(40):
        env.step(action)
    expert = make_stage_expert(env.task, 0, np.random.default_rng(0))
    z = env.physics.ee_pos()[2]
    moves = [expert.act()[2] - z for _ in range(10)]
    first = next(m for m in moves if abs(m) > 1e-3)
    assert (first > 0) == rises
