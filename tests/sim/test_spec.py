"""The action contract: shape, finiteness and bounds are checked with errors that name the problem."""

from __future__ import annotations

import numpy as np
import pytest

from sim.env import Env
from sim.spec import ACTION_DIM, ACTION_HIGH, ACTION_LOW, validate_action


def test_valid_action_passes_as_float32():
    a = validate_action([0.0, 0.0, 0.2, 0.0, 0.0, 0.5, 0.04])
    assert a.dtype == np.float32 and a.shape == (ACTION_DIM,)


def test_bounds_are_accepted():
    validate_action(ACTION_LOW)
    validate_action(ACTION_HIGH)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(6), "shape"),
        (np.zeros((1, 7)), "shape"),
        ("abc", "numeric"),
        ([0, 0, 0.2, 0, 0, 0, float("nan")], "width"),
        ([0, float("inf"), 0.2, 0, 0, 0, 0.04], "non-finite"),
        ([0, 0, 0.2, 0, 0, 0, 0.2], "width=0.2"),
        ([1.0, 0, 0.2, 0, 0, 0, 0.04], "x=1"),
        ([0, 0, -0.1, 0, 0, 0, 0.04], "z="),
        ([0, 0, 0.2, 0, 0, 4.0, 0.04], "rz="),
    ],
)
def test_bad_actions_raise_naming_the_problem(action, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[")):
        validate_action(action)


def test_bad_action_leaves_state_untouched():
    env = Env("stack3", cameras=())
    env.reset(seed=3)
    env.step(env.hold_action())
    before = env.snapshot()
    with pytest.raises(ValueError):
        env.step(np.full(7, np.nan))
    after = env.snapshot()
    assert after["step_count"] == before["step_count"]
    for key in ("qpos", "qvel", "mocap_pos", "ctrl", "time"):
        np.testing.assert_array_equal(after["physics"][key], before["physics"][key])
