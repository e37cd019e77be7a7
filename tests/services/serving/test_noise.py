"""Per-robot noise streams: a robot's draws do not depend on the other robots' requests."""

import numpy as np

from services.serving.noise import RobotStreams


def test_a_robots_draws_do_not_depend_on_the_others():
    alone, shared = RobotStreams(7), RobotStreams(7)
    r0_alone = [alone.normal("r0", (16, 7)) for _ in range(3)]
    r0_shared = []
    for _ in range(3):
        shared.normal("r1", (16, 7))
        r0_shared.append(shared.normal("r0", (16, 7)))
        shared.normal("r1", (16, 7))
    for a, b in zip(r0_alone, r0_shared, strict=True):
        np.testing.assert_array_equal(a, b)
    assert r0_alone[0].dtype == np.float32 and r0_alone[0].shape == (16, 7)


def test_robots_and_seeds_get_different_streams():
    first = RobotStreams(0).normal("r0", (16, 7))
    assert not np.array_equal(first, RobotStreams(0).normal("r1", (16, 7)))
    assert not np.array_equal(first, RobotStreams(1).normal("r0", (16, 7)))
    np.testing.assert_array_equal(first, RobotStreams(0).normal("r0", (16, 7)))  # a fresh stream repeats
