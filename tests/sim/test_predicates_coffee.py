"""Coffee predicates and failures on hand-built states: pours, ice in the cup, the stick standing, spills."""

from __future__ import annotations

import numpy as np
import pytest

from sim import geometry
from sim.env import Env
from sim.tasks.coffee import (
    CUP_INNER_RADIUS,
    DROP_RADIUS,
    DROPS_PER_PITCHER,
    ICE_HALF,
    POUR_FRACTION,
    STICK_HALF,
    Coffee,
)

AWAY = np.array([0.25, 0.25, 0.3])  # gripper parked out of the way, open
UP = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def env():
    return Env(Coffee(), cameras=())


def _park(env) -> None:
    env.physics.set_gripper_pose(AWAY, geometry.yaw_quat(0.0), 0.08)


def _drops_into_cup(env, liquid: str, n: int) -> None:
    """Stack ``n`` of ``liquid``'s drops in the cup (a loose column over its floor)."""
    c = env.task.cup_center()
    for i in range(n):
        ring, k = divmod(i, 6)
        angle = k * np.pi / 3 + ring * 0.5
        offset = 0.02 * np.array([np.cos(angle), np.sin(angle), 0.0])
        pos = c + offset + [0.0, 0.0, DROP_RADIUS + 0.001 + ring * 2.2 * DROP_RADIUS + (liquid == "coffee") * 0.03]
        env.physics.set_free_body_pose(f"{liquid}{i}", pos, UP)


def _settle(env, steps: int = 8) -> list[bool]:
    env.physics.forward()
    hold = np.array([*AWAY, 0.0, 0.0, 0.0, 0.08], dtype=np.float32)
    for _ in range(steps):
        env.step(hold)
    return env.privileged_state()["stage_predicates"]


def test_fresh_scene_has_nothing_done_and_full_pitchers(env):
    env.reset(seed=3)
    stats = env.task.liquid_stats()
    assert all(stats[q]["in_pitcher"].all() for q in ("milk", "coffee"))
    assert env.privileged_state()["stage_predicates"] == [False] * 4


def test_enough_milk_in_the_cup_is_a_pour(env):
    env.reset(seed=0)
    _park(env)
    need = int(np.ceil(POUR_FRACTION * DROPS_PER_PITCHER))
    _drops_into_cup(env, "milk", need)
    assert _settle(env)[:2] == [True, False]


def test_too_little_milk_is_no_pour(env):
    env.reset(seed=0)
    _park(env)
    _drops_into_cup(env, "milk", int(np.ceil(POUR_FRACTION * DROPS_PER_PITCHER)) - 1)
    assert _settle(env)[0] is False


def test_ice_and_stick_complete_the_task(env):
    env.reset(seed=0)
    _park(env)
    for liquid in ("milk", "coffee"):
        _drops_into_cup(env, liquid, DROPS_PER_PITCHER)
    _settle(env, 10)
    c = env.task.cup_center()
    env.physics.set_free_body_pose("ice", c + [0.015, 0.0, 0.04], UP)
    # the stick stood on the floor near the -x wall, leaning toward it by ~7 degrees
    lean = geometry.rotvec_to_quat(np.array([0.0, -0.12, 0.0]))
    foot = c + [-(CUP_INNER_RADIUS - 0.025), 0.0, 0.003]
    env.physics.set_free_body_pose("stick", foot + geometry.quat_to_mat(lean)[:, 2] * STICK_HALF[2], lean)
    preds = _settle(env, 10)
    assert preds == [True, True, True, True] and env.task.success(preds)
    assert env.task.stick_tilt() < 0.5


def test_stick_lying_across_the_cup_is_not_standing(env):
    env.reset(seed=0)
    _park(env)
    c = env.task.cup_center()
    flat = geometry.quat_mul(geometry.yaw_quat(0.3), geometry.rotvec_to_quat(np.array([0.0, np.pi / 2, 0.0])))
    env.physics.set_free_body_pose("stick", c + [0.0, 0.0, 0.1], flat)
    _settle(env, 6)
    assert not env.task.stick_standing()


def test_ice_on_the_table_is_not_in_the_cup(env):
    env.reset(seed=0)
    _park(env)
    env.physics.set_free_body_pose("ice", env.task.cup_center() + [0.0, 0.1, ICE_HALF], UP)
    assert _settle(env)[2] is False


def test_drops_on_the_table_are_spills_with_times(env):
    env.reset(seed=0)
    _park(env)
    _settle(env, 2)
    for i in range(3):
        env.physics.set_free_body_pose(f"coffee{i}", np.array([0.2, -0.25 + 0.03 * i, DROP_RADIUS + 0.02]), UP)
    _settle(env, 4)
    spills = [e for e in env.privileged_state()["failure_events"] if e["kind"] == "spilled"]
    assert spills and "coffee" in spills[0]["detail"]
    assert spills[0]["time"] == pytest.approx(spills[0]["step"] * env.control_dt, abs=1e-6)
    assert env.task.liquid_stats()["coffee"]["spilled"].sum() == 3
    assert env.observation()["state"]["objects"][env.task.objects_names.index("coffee_spilled")] == pytest.approx(0.3)


def test_a_tipped_pitcher_is_knocked_over_and_spills(env):
    env.reset(seed=0)
    _park(env)
    _settle(env, 2)
    pitcher = env.task.object_position("milk_pitcher").copy()
    side = geometry.quat_mul(env.task.object_quat("milk_pitcher"), geometry.rotvec_to_quat(np.array([np.pi / 2, 0, 0])))
    env.physics.set_free_body_pose("milk_pitcher", pitcher + [0.0, 0.0, 0.03], side)
    _settle(env, 15)
    kinds = [e["kind"] for e in env.privileged_state()["failure_events"]]
    assert "knocked_over" in kinds and "spilled" in kinds


def test_drops_travel_in_snapshots(env):
    env.reset(seed=1)
    _park(env)
    _drops_into_cup(env, "milk", 5)
    _settle(env, 3)
    snap = env.snapshot()
    after = [_settle(env, 3), env.task.drop_positions("milk").copy()]
    env.reset(seed=2)
    env.restore(snap)
    assert [_settle(env, 3), env.task.drop_positions("milk").copy()][0] == after[0]
    np.testing.assert_array_equal(env.task.drop_positions("milk"), after[1])
    assert env.task.liquid_stats()["milk"]["in_cup"].sum() == 5


def test_shooter_c_is_sixteen():
    assert Coffee.shooter_consecutive_ok == 16
