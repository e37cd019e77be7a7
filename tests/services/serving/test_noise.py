"""Episode noise streams: an episode's draws depend on its seed and its own requests, nothing else."""

import numpy as np
import pytest

from services.serving.noise import EpisodeNoise, EpisodeRef, EpisodeStreams, scaled

SHAPE = (16, 7)


def _draws(streams, ref, count=3):
    return [streams.normal(ref, SHAPE) for _ in range(count)]


def test_a_robots_draws_do_not_depend_on_the_others():
    alone, shared = EpisodeStreams(7), EpisodeStreams(7)
    r0, r1 = EpisodeRef("r0", episode=5, seed=11), EpisodeRef("r1", episode=9, seed=12)
    r0_alone = _draws(alone, r0)
    r0_shared = []
    for _ in range(3):
        shared.normal(r1, SHAPE)
        r0_shared.append(shared.normal(r0, SHAPE))
        shared.normal(r1, SHAPE)
    for a, b in zip(r0_alone, r0_shared, strict=True):
        np.testing.assert_array_equal(a, b)
    assert r0_alone[0].dtype == np.float32 and r0_alone[0].shape == SHAPE


def test_a_seeded_episode_plays_the_same_on_any_robot_after_any_history():
    fresh = _draws(EpisodeStreams(7), EpisodeRef("r0", episode=0, seed=42))
    used = EpisodeStreams(7)
    _draws(used, EpisodeRef("r1", episode=3, seed=41), 5)  # an earlier episode on the same robot
    later = _draws(used, EpisodeRef("r1", episode=4, seed=42))
    for a, b in zip(fresh, later, strict=True):
        np.testing.assert_array_equal(a, b)
    replayed = _draws(used, EpisodeRef("r1", episode=5, seed=42))  # the seed again, as a new episode: afresh
    np.testing.assert_array_equal(replayed[0], fresh[0])


def test_within_an_episode_and_across_seeds_the_draws_differ():
    streams = EpisodeStreams(0)
    first, second = _draws(streams, EpisodeRef("r0", episode=0, seed=1), 2)
    assert not np.array_equal(first, second)
    assert not np.array_equal(first, EpisodeStreams(0).normal(EpisodeRef("r0", episode=0, seed=2), SHAPE))
    assert not np.array_equal(first, EpisodeStreams(1).normal(EpisodeRef("r0", episode=0, seed=1), SHAPE))


def test_a_robot_without_seeds_keeps_one_stream_across_its_episodes():
    streams = EpisodeStreams(0)
    first = streams.normal(EpisodeRef("real", episode=0), SHAPE)
    second = streams.normal(EpisodeRef("real", episode=1), SHAPE)
    assert not np.array_equal(first, second)  # a new episode does not replay the last one's noise
    np.testing.assert_array_equal(first, EpisodeStreams(0).normal(EpisodeRef("real", episode=7), SHAPE))
    assert not np.array_equal(first, EpisodeStreams(0).normal(EpisodeRef("other"), SHAPE))


def test_a_scaled_draw_is_the_draw_times_the_scale_and_the_draw_itself_at_one():
    draw = EpisodeStreams(3).normal(EpisodeRef("r0", episode=0, seed=1), SHAPE)
    assert scaled(draw, 1.0) is draw  # the default changes no bit of what a server sampled before
    half = scaled(draw, 0.5)
    assert half.dtype == np.float32
    np.testing.assert_array_equal(half, draw * np.float32(0.5))
    assert not scaled(draw, 0.0).any()


class _Recorder:
    """A stand-in model that returns the noise it was given."""

    noise_shape = SHAPE

    class config:  # noqa: N801 - what EpisodeNoise reads of a model's config
        noise_seed = 3

    def sample(self, obs, noise):
        return noise


def test_episode_noise_draws_the_servers_stream_at_its_scale_and_passes_given_noise_through():
    obs = {"robot_id": "r0", "episode": 0, "seed": 1}
    draw = EpisodeStreams(3).normal(EpisodeRef("r0", episode=0, seed=1), SHAPE)
    np.testing.assert_array_equal(EpisodeNoise(_Recorder(), 0.3).sample(obs), draw * np.float32(0.3))
    given = np.ones(SHAPE, np.float32)
    np.testing.assert_array_equal(EpisodeNoise(_Recorder(), 0.3).sample(obs, given), given)
    with pytest.raises(ValueError, match="noise scale"):
        EpisodeNoise(_Recorder(), 1.5)
