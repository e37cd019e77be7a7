"""Failure events come from ground truth, with the step and sim time they happened at."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.geometry import rotvec_to_quat, yaw_quat
from sim.tasks.stack3 import CUBE_HALF

H = CUBE_HALF


@pytest.fixture()
def env():
    env = Env("stack3", cameras=())
    env.reset(seed=0)
    return env


def _kinds(env) -> list[str]:
    return [e["kind"] for e in env.privileged_state()["failure_events"]]


def _action(pos, width, yaw=0.0) -> np.ndarray:
    return np.array([*pos, 0.0, 0.0, yaw, width], dtype=np.float32)


def _grasp_red_at(env, pos):
    p = env.physics
    p.set_free_body_pose("red", np.asarray(pos, float), np.array([1.0, 0, 0, 0]))
    p.set_gripper_pose(np.asarray(pos, float), yaw_quat(0.0), 2 * H + 0.004)
    p.forward()
    for _ in range(3):
        env.step(_action(pos, 0.0))
    assert p.is_grasped(env.task.group["red"])


def test_opening_in_the_air_is_a_drop(env):
    _grasp_red_at(env, (0.15, 0.15, 0.15))
    env.step(_action((0.15, 0.15, 0.15), 0.08))
    env.step(_action((0.15, 0.15, 0.15), 0.08))
    events = env.privileged_state()["failure_events"]
    drops = [e for e in events if e["kind"] == "object_dropped"]
    assert drops and "red" in drops[0]["detail"]
    assert drops[0]["step"] >= 4 and drops[0]["time"] == pytest.approx(drops[0]["step"] * env.control_dt, abs=1e-6)


def test_tower_pushed_over_is_knocked_over(env):
    p = env.physics
    p.set_free_body_pose("green", np.array([0.0, 0.0, H]), np.array([1.0, 0, 0, 0]))
    p.set_free_body_pose("red", np.array([0.0, 0.0, 3 * H]), np.array([1.0, 0, 0, 0]))
    p.set_gripper_pose(np.array([-0.12, 0.0, 3 * H]), yaw_quat(0.0), 0.0)
    p.forward()
    env.step(_action((-0.12, 0.0, 3 * H), 0.0))
    assert env.privileged_state()["stage_predicates"][1]
    for _ in range(8):  # sweep through the top cube
        env.step(_action((0.12, 0.0, 3 * H), 0.0))
    assert "knocked_over" in _kinds(env)
    assert env.privileged_state()["progress_count"] == 2  # achieved before it was undone
    assert env.privileged_state()["stage_index"] == 0


def test_closing_next_to_a_cube_is_a_missed_grasp(env):
    red = np.array([-0.15, 0.15, H])  # clear of the other cubes of seed 0
    env.physics.set_free_body_pose("red", red, np.array([1.0, 0, 0, 0]))
    beside = red + np.array([0.0, H + 0.013, 0.0])  # jaws close along x, the pads just miss the cube
    env.physics.set_gripper_pose(beside + np.array([0, 0, 0.05]), yaw_quat(0.0), 0.08)
    env.physics.forward()
    for _ in range(4):
        env.step(_action(beside, 0.08))
    for _ in range(4):
        env.step(_action(beside, 0.0))
    assert "missed_grasp" in _kinds(env)


def test_standing_still_is_a_stall(env):
    hold = env.hold_action()
    for _ in range(int(5.0 / env.control_dt)):
        env.step(hold)
    assert _kinds(env).count("stalled") == 1


def test_rotation_target_is_tracked(env):
    target = np.array([0.0, 0.0, 0.7])
    for _ in range(10):
        env.step(np.array([0.0, 0.0, 0.2, *target, 0.08], dtype=np.float32))
    q = env.physics.ee_quat()
    assert abs(abs(float(np.dot(q, rotvec_to_quat(target)))) - 1.0) < 1e-3
