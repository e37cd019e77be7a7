"""Same seed and actions give identical trajectories; snapshot -> restore -> replay is exact."""

from __future__ import annotations

import numpy as np
import pytest

from sim.experts.compose import TaskExpert


def _expert_actions(env, seed: int, steps: int) -> list[np.ndarray]:
    env.reset(seed=seed)
    expert = TaskExpert.for_env(env, np.random.default_rng(seed))
    actions = []
    for _ in range(steps):
        actions.append(expert.act())
        env.step(actions[-1])
    return actions


def _replay(env, seed: int, actions) -> list[np.ndarray]:
    env.reset(seed=seed)
    return [np.concatenate([env.step(a)[0]["state"]["objects"], env.physics.data.qpos]) for a in actions]


def test_same_seed_and_actions_give_identical_trajectories(state_env):
    actions = _expert_actions(state_env, seed=5, steps=40)
    first = _replay(state_env, 5, actions)
    second = _replay(state_env, 5, actions)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


def test_different_seeds_give_different_scenes(state_env):
    a = state_env.reset(seed=1)[0]["state"]["objects"]
    b = state_env.reset(seed=2)[0]["state"]["objects"]
    assert not np.allclose(a, b)


def test_snapshot_restore_replay_is_exact(state_env):
    actions = _expert_actions(state_env, seed=7, steps=50)
    state_env.reset(seed=7)
    for a in actions[:20]:
        state_env.step(a)
    snap = state_env.snapshot()
    tail = [state_env.step(a)[0]["state"] for a in actions[20:]]
    privileged = state_env.privileged_state()
    state_env.reset(seed=99)  # wander off, then come back
    state_env.restore(snap)
    replay = [state_env.step(a)[0]["state"] for a in actions[20:]]
    for a, b in zip(tail, replay, strict=True):
        np.testing.assert_array_equal(a["proprio"], b["proprio"])
        np.testing.assert_array_equal(a["objects"], b["objects"])
    assert state_env.privileged_state() == privileged


def test_snapshot_round_trips_through_the_wire_codec(state_env):
    """Snapshots are plain dicts of arrays and scalars: the bus's msgpack codec carries them."""
    codec = pytest.importorskip("shared.codec")
    state_env.reset(seed=3)
    state_env.step(state_env.hold_action())
    loaded = codec.unpackb(codec.packb(state_env.snapshot()))
    expected = state_env.step(state_env.hold_action())[0]["state"]["objects"]
    state_env.restore(loaded)
    np.testing.assert_array_equal(state_env.step(state_env.hold_action())[0]["state"]["objects"], expected)


def test_snapshot_restores_into_a_fresh_env(state_env):
    """A snapshot carries everything: a new Env (another process, say) continues identically."""
    from sim.env import Env

    actions = _expert_actions(state_env, seed=8, steps=30)
    state_env.reset(seed=8)
    for a in actions[:15]:
        state_env.step(a)
    snap = state_env.snapshot()
    fresh = Env(state_env.task.name, cameras=())
    fresh.restore(snap)
    for a in actions[15:]:
        expected = state_env.step(a)[0]["state"]
        got = fresh.step(a)[0]["state"]
        np.testing.assert_array_equal(expected["objects"], got["objects"])
    assert fresh.privileged_state() == state_env.privileged_state()


def test_snapshot_of_another_task_is_refused(state_env):
    from sim.env import Env

    other = "drawer" if state_env.task.name == "stack3" else "stack3"
    with pytest.raises(ValueError, match="task"):
        state_env.restore(Env(other, cameras=()).snapshot())
