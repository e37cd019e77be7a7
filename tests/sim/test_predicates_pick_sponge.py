"""Pick Sponge on hand-built states: the sponge is a deformable flex, picked = lifted and held 0.5 s."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.geometry import yaw_quat
from sim.tasks.pick_sponge import HOLD_SECONDS, SPONGE_SIZE


@pytest.fixture(scope="module")
def env():
    return Env("pick_sponge", cameras=())


def _grasp_at(env, xy=(0.05, -0.05), yaw=0.3):
    """Sponge at ``xy``, the gripper open around it across its short side, then closed."""
    env.reset(seed=0)
    p, task = env.physics, env.task
    task.sponge.place(np.asarray(xy), yaw)
    grip = np.array([xy[0], xy[1], 0.021])
    p.set_gripper_pose(grip, yaw_quat(yaw + np.pi / 2), 0.075)
    p.forward()
    action = np.array([*grip, 0.0, 0.0, yaw + np.pi / 2, 0.0], dtype=np.float32)
    for _ in range(4):
        env.step(action)
    return action


def test_sponge_is_a_flex_not_a_rigid_body(env):
    m = env.physics.model
    assert m.nflex == 1 and m.flex_dim[0] == 3
    assert "sponge" not in [m.body(b).name for b in range(m.nbody)]


def test_sponge_on_the_table_is_not_picked(env):
    env.reset(seed=1)
    assert env.task.stage_predicates() == [False]
    assert env.task.sponge.bottom() < 0.005


def test_squeezed_sponge_deforms_and_is_grasped(env):
    _grasp_at(env)
    task = env.task
    assert env.physics.is_grasped(task.group["sponge"])
    width = float(np.linalg.norm(task.sponge.axes()[:, 1]))
    assert width < SPONGE_SIZE[1] - 0.005  # squashed between the pads
    assert task.stage_predicates() == [False]  # grasped but still on the table


def test_lifted_counts_only_after_the_hold(env):
    action = _grasp_at(env)
    action[2] = 0.15
    picked_at = None
    for step in range(40):
        env.step(action)
        if env.task.stage_predicates()[0]:
            picked_at = step
            break
    assert picked_at is not None
    hold_start = env.task.tracker["hold_since"]
    assert env.physics.data.time - hold_start >= HOLD_SECONDS - 1e-6
    assert env.monitor.success


def test_opening_in_the_air_drops_the_sponge(env):
    action = _grasp_at(env)
    action[2] = 0.15
    for _ in range(12):
        env.step(action)
    action[6] = 0.08
    for _ in range(3):
        env.step(action)
    kinds = [e["kind"] for e in env.privileged_state()["failure_events"]]
    assert "object_dropped" in kinds and env.task.stage_predicates() == [False]


def test_flex_state_replays_bit_identically_after_restore(env):
    """The sponge's whole state is its nodes' joints: a snapshot replays every vertex exactly."""
    action = _grasp_at(env)
    snap = env.snapshot()
    action[2] = 0.12
    first = []
    for _ in range(6):
        env.step(action)
        first.append(env.physics.data.flexvert_xpos.copy())
    env.reset(seed=9)
    env.restore(snap)
    for expected in first:
        env.step(action)
        np.testing.assert_array_equal(env.physics.data.flexvert_xpos, expected)


def test_sponge_skill_demos_share_the_cube_pick_instruction_scheme(tmp_path):
    """`skillshot demos` records sponge picks under "pick up the sponge", as Stack-3's "pick up the red cube"."""
    dataset = pytest.importorskip("shared.dataset")
    from sim.demos import main
    from sim.registry import TASKS

    out = tmp_path / "sponge"
    assert main(["--task", "pick_sponge", "--n", "1", "--kind", "skill", "--out", str(out), "--cameras", "none"]) == 0
    assert dataset.DatasetReader(out).task_of(0) == "pick up the sponge"
    pick = {s.primitive for s in TASKS["stack3"].stages} & {s.primitive for s in TASKS["pick_sponge"].stages}
    assert pick == {"pick"}
