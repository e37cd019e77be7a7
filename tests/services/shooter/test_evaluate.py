"""Unaided evaluation episodes on the real sim: the chunk a policy gives is executed ``n_exec`` actions at a time."""

import numpy as np
import pytest

from services.shooter.evaluate import run_episode
from services.sim.robot import SimRobot
from sim.env import Env


class Hold:
    """Holds the gripper where it is, in chunks of 16 actions; counts its chunks."""

    def __init__(self, robot):
        self.robot, self.chunks = robot, 0

    def sample(self, obs, noise=None):
        self.chunks += 1
        return np.tile(self.robot.hold_action(), (16, 1))


@pytest.fixture
def robot():
    return SimRobot("eval", Env("stack3", cameras=(), time_limit_s=4.0))  # 40 steps


@pytest.mark.parametrize(("n_exec", "chunks"), [(8, 5), (4, 10)])
def test_an_episode_asks_the_policy_again_every_n_exec_actions(robot, n_exec, chunks):
    policy = Hold(robot)
    outcome = run_episode(robot, policy, "stack", seed=0, n_exec=n_exec)
    assert (outcome.steps, policy.chunks, outcome.success) == (40, chunks, False)


@pytest.mark.parametrize(("n_exec", "message"), [(0, "n_exec must be >= 1"), (17, "more than the policy's chunk of 16")])
def test_an_n_exec_outside_the_chunk_is_refused(robot, n_exec, message):
    with pytest.raises(ValueError, match=message):
        run_episode(robot, Hold(robot), "stack", seed=0, n_exec=n_exec)
