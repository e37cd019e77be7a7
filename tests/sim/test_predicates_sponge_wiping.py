"""Sponge Wiping on hand-built states: markers wiped by pressing the sponge in the bowl, sponge stored;
and the pick expert sliding a sponge clear of the bowl it lies against."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.experts.compose import make_stage_expert
from sim.experts.rollout import run_skill_demo, run_task_demo
from sim.geometry import yaw_quat
from sim.tasks.sponge_wiping import WIPE_FRACTION

AWAY = np.array([0.0, -0.3, 0.3])


@pytest.fixture(scope="module")
def env():
    return Env("sponge_wiping", cameras=())


def _park(env, steps=3):
    for _ in range(steps):
        env.step(np.array([*AWAY, 0.0, 0.0, 0.0, 0.08], dtype=np.float32))


def _sponge_at(env, xy, lift=0.0, yaw=0.0):
    env.reset(seed=0)
    env.physics.set_gripper_pose(AWAY, yaw_quat(0.0), 0.08)
    env.task.sponge.place(np.asarray(xy, float), yaw, lift)
    env.physics.forward()


def test_fresh_scene_is_dirty_and_nothing_is_done(env):
    env.reset(seed=3)
    assert env.task.wiped_fraction() == 0.0
    assert env.privileged_state()["stage_predicates"] == [False, False, False]


def _sponge_resting_in_bowl(env) -> np.ndarray:
    """Reset (seed 0), drop the sponge onto the bowl's floor, let it settle; the bowl's centre."""
    env.reset(seed=0)
    bowl = env.task.bowl_center()
    _sponge_at(env, bowl[:2], lift=bowl[2])
    _park(env, 4)
    return bowl


def test_resting_sponge_wipes_the_markers_under_it_only(env):
    _sponge_resting_in_bowl(env)
    fraction = env.task.wiped_fraction()
    assert 0.0 < fraction < WIPE_FRACTION  # the footprint covers some markers, not the whole floor
    assert env.task.objects_state()[-1] == pytest.approx(fraction)


def test_sponge_above_the_bowl_wipes_nothing(env):
    env.reset(seed=0)
    bowl = env.task.bowl_center()
    _sponge_at(env, bowl[:2], lift=0.05)  # judged before it falls
    env.task.stage_predicates()
    assert env.task.wiped_fraction() == 0.0


def test_wiped_markers_survive_snapshot_and_restore(env):
    bowl = _sponge_resting_in_bowl(env)
    snap, fraction = env.snapshot(), env.task.wiped_fraction()
    env.reset(seed=5)
    env.restore(snap)
    env.step(np.array([*AWAY, 0.0, 0.0, 0.0, 0.08], dtype=np.float32))
    assert env.task.wiped_fraction() >= fraction > 0.0
    np.testing.assert_allclose(env.task.bowl_center(), bowl)  # the fixed bowl's pose travels too


def test_sponge_resting_in_the_tray_is_placed(env):
    env.reset(seed=0)
    tray = env.task.tray_center()
    _sponge_at(env, tray[:2], lift=tray[2])
    _park(env, 3)
    preds = env.task.stage_predicates()
    assert preds[2] and preds[0] and not preds[1]  # stored unwashed: the wipe stage is still to do


def test_sponge_on_the_table_is_not_in_the_tray(env):
    env.reset(seed=0)
    tray = env.task.tray_center()
    _sponge_at(env, tray[:2] + np.array([0.0, 0.15]))
    _park(env, 3)
    assert env.task.stage_predicates()[2] is False


def test_experts_wipe_and_store(env):
    assert run_task_demo(env, 0)["success"]
    assert run_skill_demo(env, 1, seed=3)["success"]  # the wipe primitive from a perturbed start


@pytest.mark.parametrize("gap", [0.112, 0.125])
def test_pick_slides_a_sponge_lying_against_the_bowl_clear_then_picks_it(env, gap):
    """Long side to the bowl: the pad on the bowl side lands on the rim, so the sponge is dragged off first."""
    env.reset(seed=0)
    bowl = env.task.bowl_center()
    _sponge_at(env, bowl[:2] - np.array([0.0, gap]), yaw=0.0)  # short axis, the jaws' axis, toward the bowl
    _park(env, 3)
    start = env.task.sponge.center().copy()
    expert = make_stage_expert(env.task, 0, np.random.default_rng(0))
    phases = set()
    for _ in range(150):
        if expert.done():
            break
        env.step(expert.act())
        phases.add(expert.phase)
    assert "slide" in phases and expert.done()
    assert env.privileged_state()["failure_events"] == []  # pressing on it is no missed grasp
    assert np.linalg.norm(start[:2] - bowl[:2]) < 0.13
