"""The report's wording of per-episode rates."""

import math

from services.improve.report import of_episodes


def test_a_per_episode_rate_shows_the_count_it_comes_from():
    assert of_episodes(1 / 3, 9) == "0.33 (3 of 9)"
    assert of_episodes(1.0, 1) == "1.00 (1 of 1)"


def test_an_undefined_or_uncounted_rate_is_shown_as_such():
    assert of_episodes(math.nan, 0) == "-"
    assert of_episodes(None, 4) == "-"
    assert of_episodes(0.5, None) == "0.50"
