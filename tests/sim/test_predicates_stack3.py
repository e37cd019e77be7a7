"""Stack-3 predicates on hand-built states (MimicGen "on top": above, in contact, not grasped)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.geometry import yaw_quat
from sim.monitor import leading_true
from sim.tasks.stack3 import CUBE_HALF

H = CUBE_HALF
UP = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def env():
    return Env("stack3", cameras=())


def _arrange(env, poses: dict[str, tuple], gripper=((0.0, 0.25, 0.3), 0.08), settle: bool = True) -> list[bool]:
    env.reset(seed=0)
    p = env.physics
    for name, pos in poses.items():
        p.set_free_body_pose(name, np.asarray(pos, float), UP)
    p.set_gripper_pose(np.asarray(gripper[0], float), yaw_quat(0.0), gripper[1])
    p.forward()
    if settle:
        for _ in range(3):
            p.apply_control(np.asarray(gripper[0]), yaw_quat(0.0), 0.0 if gripper[1] < 0.08 else 0.08)
    return env.task.stage_predicates()


def test_cubes_on_the_table_achieve_nothing(env):
    preds = _arrange(env, {"green": (0, 0, H), "red": (0.1, 0, H), "blue": (-0.1, 0, H)})
    assert preds == [False, False, False, False]


def test_resting_on_top_and_released_is_placed(env):
    preds = _arrange(env, {"green": (0, 0, H), "red": (0.003, -0.002, 3 * H), "blue": (-0.1, 0.1, H)})
    assert preds[:2] == [True, True] and preds[2:] == [False, False]


def test_full_tower_is_success(env):
    preds = _arrange(env, {"green": (0, 0, H), "red": (0, 0, 3 * H), "blue": (0, 0, 5 * H)})
    assert preds == [True, True, True, True] and env.task.success(preds)


def test_cube_in_the_air_is_not_on_top(env):
    # no settling: the red cube hovers 3 cm above the green one
    preds = _arrange(env, {"green": (0, 0, H), "red": (0, 0, 3 * H + 0.03), "blue": (-0.1, 0.1, H)}, settle=False)
    assert preds[1] is False


def test_cube_beside_the_tower_is_not_on_top(env):
    preds = _arrange(env, {"green": (0, 0, H), "red": (2.2 * H, 0, H), "blue": (-0.1, 0.1, H)})
    assert preds[1] is False


def test_blue_on_red_off_the_tower_does_not_count_as_progress(env):
    preds = _arrange(env, {"green": (0.1, 0.1, H), "red": (0, 0, H), "blue": (0, 0, 3 * H)})
    assert preds == [False, False, True, True]
    assert leading_true(preds) == 0 and not env.task.success(preds)


def test_on_top_but_still_grasped_is_not_placed_but_is_picked(env):
    # the gripper closes on the red cube resting on the green one
    preds = _arrange(env, {"green": (0, 0, H), "red": (0, 0, 3 * H), "blue": (-0.1, 0.1, H)},
                     gripper=((0, 0, 3 * H), 2 * H + 0.004))
    assert env.physics.is_grasped(env.task.group["red"])
    assert preds[1] is False


def test_picked_needs_grasp_and_lift(env):
    preds = _arrange(env, {"green": (0, 0, H), "red": (0.1, 0, H), "blue": (-0.1, 0.1, H)},
                     gripper=((0.1, 0, H), 2 * H + 0.004))
    assert env.physics.is_grasped(env.task.group["red"]) and preds[0] is False  # grasped, still on table
    p = env.physics
    for _ in range(6):
        p.apply_control(np.array([0.1, 0, 0.15]), yaw_quat(0.0), 0.0)
    assert env.task.stage_predicates()[0] is True
