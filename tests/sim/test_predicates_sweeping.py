"""Sweeping predicates and failure events on hand-built states: broom picked, blocks in the zone, hung."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.geometry import yaw_quat
from sim.tasks.sweeping import BLOCK_HALF, GRIP_HEIGHT, HANDLE_HALF, N_BLOCKS, ZONE_HALF, Sweeping

AWAY = np.array([0.25, -0.3, 0.3])  # gripper parked clear of everything, open
UP = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def env():
    return Env(Sweeping(), cameras=())


def _step(env, pos, width, yaw=0.0, n=1):
    for _ in range(n):
        env.step(np.array([*pos, 0.0, 0.0, yaw, width], dtype=np.float32))


def _park(env, steps=3):
    env.physics.set_gripper_pose(AWAY, yaw_quat(0.0), 0.08)
    env.physics.forward()
    _step(env, AWAY, 0.08, n=steps)


def _blocks_in_zone(env, k: int) -> None:
    """The first ``k`` blocks resting in the zone (spread out), the others well outside it."""
    task, p = env.task, env.physics
    centre = task.zone_center()
    for i in range(N_BLOCKS):
        if i < k:
            xy = centre + np.array([0.04 * (i % 3) - 0.04, 0.05 * (i // 3) - 0.025])
        else:
            xy = np.array([-0.1 + 0.04 * i, -0.25])
        p.set_free_body_pose(f"block{i}", np.array([xy[0], xy[1], BLOCK_HALF]), UP)
    p.forward()


def _grasp_broom_on_table(env, xy=(0.0, -0.05), yaw=0.3):
    task, p = env.task, env.physics
    task.place_broom(np.asarray(xy, float), yaw)
    grip = np.array([xy[0], xy[1], GRIP_HEIGHT - 0.003])
    p.set_gripper_pose(grip, yaw_quat(yaw + np.pi / 2), 2 * HANDLE_HALF[1] + 0.004)
    p.forward()
    _step(env, grip, 0.0, yaw + np.pi / 2, n=3)
    assert p.is_grasped(task.group["broom"])
    return grip, yaw + np.pi / 2


def _kinds(env) -> list[str]:
    return [e["kind"] for e in env.privileged_state()["failure_events"]]


def test_fresh_scene_has_the_broom_on_its_hook_and_nothing_done(env):
    for seed in range(5):
        env.reset(seed=seed)
        assert env.task.broom_hung()
        assert not env.task.blocks_in_zone().any()
        assert env.privileged_state()["stage_predicates"] == [False] * 8


def test_resets_randomise_blocks_zone_and_hook(env):
    states = [env.reset(seed=s)[0]["state"]["objects"] for s in (1, 2)]
    assert not np.allclose(states[0][9:27], states[1][9:27])  # blocks
    assert not np.allclose(states[0][27:], states[1][27:])  # zone and hook


def test_lifting_the_broom_picks_it_and_sweeping_low_keeps_it_picked(env):
    env.reset(seed=0)
    grip, yaw = _grasp_broom_on_table(env)
    assert env.task.stage_predicates()[0] is False  # grasped on the table is not picked up yet
    _step(env, grip + [0, 0, 0.08], 0.0, yaw, n=6)
    assert env.task.picked("broom") and env.task.stage_predicates()[0]
    _step(env, grip + [0, 0, 0.003], 0.0, yaw, n=8)  # back down, bristles on the table: still in hand
    assert not env.task.picked("broom") and env.task.stage_predicates()[0]
    _step(env, grip + [0, 0, 0.003], 0.08, yaw, n=4)  # let go
    assert env.task.stage_predicates()[0] is False


@pytest.mark.parametrize("k", [1, 3, 5])
def test_blocks_in_the_zone_count_one_stage_each(env, k):
    env.reset(seed=0)
    _blocks_in_zone(env, k)
    _park(env)
    preds = env.task.stage_predicates()
    assert preds[:k + 1] == [True] * (k + 1) and preds[k + 1:] == [False] * (7 - k)


def test_a_block_on_the_zone_edge_or_in_the_air_does_not_count(env):
    env.reset(seed=0)
    _blocks_in_zone(env, 0)
    centre = env.task.zone_center()
    edge = centre + [ZONE_HALF[0] + 0.002, 0.0]  # centre just outside, most of it over the zone
    env.physics.set_free_body_pose("block0", np.array([*edge, BLOCK_HALF]), UP)
    env.physics.set_free_body_pose("block1", np.array([*centre, 0.08]), UP)
    env.physics.forward()
    assert not env.task.blocks_in_zone()[:2].any()


def test_all_blocks_in_and_broom_hung_is_success(env):
    env.reset(seed=0)
    _blocks_in_zone(env, N_BLOCKS)
    env.task.hang_broom()
    _park(env, 5)
    preds = env.task.stage_predicates()
    assert preds == [True] * 8 and env.task.success(preds)


def test_all_blocks_in_but_broom_on_the_table_is_not_done(env):
    env.reset(seed=0)
    _blocks_in_zone(env, N_BLOCKS)
    env.task.place_broom(np.array([0.0, 0.0]), 0.0)
    _park(env, 5)
    assert env.task.stage_predicates() == [True] * 7 + [False]


def test_a_broom_the_gripper_still_touches_is_not_hung(env):
    env.reset(seed=0)
    broom = env.task.object_position("broom").copy()
    yaw = env.task.broom_yaw() + np.pi / 2
    env.physics.set_gripper_pose(broom - [0, 0, 0.003], yaw_quat(yaw), 2 * HANDLE_HALF[1] + 0.004)
    env.physics.forward()
    _step(env, broom - [0, 0, 0.003], 0.0, yaw, n=3)
    assert not env.task.broom_hung()


def test_dropping_the_broom_in_the_air_is_a_failure_event(env):
    env.reset(seed=0)
    grip, yaw = _grasp_broom_on_table(env)
    _step(env, grip + [0, 0, 0.12], 0.0, yaw, n=8)
    _step(env, grip + [0, 0, 0.12], 0.08, yaw, n=4)
    events = env.privileged_state()["failure_events"]
    assert events and events[0]["kind"] == "object_dropped" and events[0]["detail"].startswith("broom")
    assert events[0]["time"] == pytest.approx(events[0]["step"] * env.control_dt)


def test_a_block_off_the_table_and_one_swept_back_out_are_failures(env):
    env.reset(seed=0)
    _blocks_in_zone(env, 2)
    _park(env)
    p = env.physics
    p.set_free_body_pose("block0", np.array([0.5, 0.5, -0.2]), UP)  # over the edge, falling
    p.set_free_body_pose("block1", np.array([0.0, 0.3, BLOCK_HALF]), UP)  # back out of the zone
    p.forward()
    _step(env, AWAY, 0.08, n=2)
    details = [e["detail"] for e in env.privileged_state()["failure_events"]]
    assert "block0 was knocked off the table" in details
    assert "block1 was pushed back out of the zone" in details
    assert set(_kinds(env)) == {"object_dropped", "knocked_over"}


def test_knocking_the_broom_off_its_hook_is_a_failure(env):
    env.reset(seed=0)
    env.task.place_broom(np.array([0.0, 0.0]), 0.0)  # gone from the hook without the gripper
    env.physics.forward()
    _step(env, env.hold_action()[:3], 0.08, n=2)
    assert "the broom fell off its hook" in [e["detail"] for e in env.privileged_state()["failure_events"]]


def test_objects_state_layout(env):
    obs, _ = env.reset(seed=3)
    objects = obs["state"]["objects"]
    task = env.task
    assert objects.shape == (len(task.objects_names),) == (31,)
    np.testing.assert_allclose(objects[:3], task.object_position("broom"), atol=1e-6)
    np.testing.assert_allclose(objects[27:29], task.zone_center(), atol=1e-6)
    np.testing.assert_allclose(objects[29:31], task.hook_position()[:2], atol=1e-6)
