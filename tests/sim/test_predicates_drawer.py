"""Drawer predicates on hand-built states: open, tape inside (resting, not held), closed with tape."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.geometry import yaw_quat
from sim.tasks.drawer import CABINET_HALF, CABINET_POS, TAPE_HALF_HEIGHT

UP = np.array([1.0, 0.0, 0.0, 0.0])
AWAY = ((0.0, -0.25, 0.3), 0.08)  # gripper parked out of the way, open


@pytest.fixture(scope="module")
def env():
    return Env("drawer", cameras=())


def _arrange(env, opening: float, tape: str | tuple, gripper=AWAY, settle: int = 3) -> list[bool]:
    """``tape`` is "inside", "hover" (inside, 3 cm up), "cabinet_top" or a table position."""
    env.reset(seed=0)
    task, p = env.task, env.physics
    task.set_opening(opening)
    p.forward()
    center = task.drawer_center()
    positions = {
        "inside": center + [0.0, 0.0, TAPE_HALF_HEIGHT],
        "hover": center + [0.0, 0.0, TAPE_HALF_HEIGHT + 0.03],
        "cabinet_top": np.array([CABINET_POS[0], CABINET_POS[1], 2 * CABINET_HALF[2] + TAPE_HALF_HEIGHT]),
    }
    p.set_free_body_pose("tape", positions[tape] if isinstance(tape, str) else np.asarray(tape, float), UP)
    p.set_gripper_pose(np.asarray(gripper[0], float), yaw_quat(0.0), gripper[1])
    p.forward()
    for _ in range(settle):
        p.apply_control(np.asarray(gripper[0], float), yaw_quat(0.0), 0.0 if gripper[1] < 0.08 else 0.08)
    return task.stage_predicates()


def test_closed_drawer_and_tape_on_table(env):
    assert _arrange(env, 0.0, (0.2, -0.1, TAPE_HALF_HEIGHT)) == [False, False, False]


def test_open_drawer_achieves_only_the_first_stage(env):
    assert _arrange(env, 0.125, (0.2, -0.1, TAPE_HALF_HEIGHT)) == [True, False, False]


def test_tape_resting_inside_is_placed(env):
    assert _arrange(env, 0.125, "inside") == [True, True, False]


def test_tape_in_the_air_above_the_drawer_is_not_placed(env):
    assert _arrange(env, 0.125, "hover", settle=0)[1] is False


def test_tape_inside_but_still_grasped_is_not_placed(env):
    env.reset(seed=0)
    env.task.set_opening(0.125)
    env.physics.forward()
    grip = env.task.drawer_center() + [0.0, 0.0, 0.022]  # pad tips just above the floor
    preds = _arrange(env, 0.125, "inside", gripper=(tuple(grip), 0.06))
    assert env.physics.is_grasped(env.task.group["tape"]) and preds[1] is False


def test_tape_on_the_cabinet_is_not_inside(env):
    assert _arrange(env, 0.0, "cabinet_top") == [False, False, False]


def test_closed_with_tape_inside_is_success(env):
    preds = _arrange(env, 0.0, "inside")
    assert preds == [True, True, True] and env.task.success(preds)


def test_half_open_with_tape_inside_keeps_open_credited(env):
    assert _arrange(env, 0.05, "inside") == [True, True, False]


def test_blocked_drawer_while_pushing_is_jammed(env):
    _arrange(env, 0.1, (0.2, -0.1, TAPE_HALF_HEIGHT))
    dof = env.physics.model.jnt_dofadr[env.physics.model.joint("drawer").id]
    damping = env.physics.model.dof_damping[dof]
    env.physics.model.dof_damping[dof] = 1e6  # something wedged in the runners
    try:
        handle = env.task.handle_position()
        push_from = handle + [0.0, -0.035, 0.0]
        for target in [push_from + [0, 0, 0.08]] * 6 + [push_from] * 6 + [handle + [0.0, 0.03, 0.0]] * 20:
            env.step(np.array([*target, 0.0, 0.0, 0.0, 0.0], dtype=np.float32))
        kinds = [e["kind"] for e in env.privileged_state()["failure_events"]]
        assert "drawer_jammed" in kinds
    finally:
        env.physics.model.dof_damping[dof] = damping


def test_closing_above_the_handle_is_a_missed_grasp(env):
    _arrange(env, 0.0, (0.2, -0.1, TAPE_HALF_HEIGHT))
    beside = env.task.handle_position() + [0.0, 0.0, 0.035]  # closing just above the bar
    for width in [0.045] * 10 + [0.0] * 6:
        env.step(np.array([*beside, 0.0, 0.0, np.pi / 2, width], dtype=np.float32))
    kinds = [e["kind"] for e in env.privileged_state()["failure_events"]]
    assert "missed_grasp" in kinds
