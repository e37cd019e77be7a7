"""The report's wording: per-episode rates, the verify rule."""

import math

from services.improve.report import of_episodes


def test_a_per_episode_rate_shows_the_count_it_comes_from():
    assert of_episodes(1 / 3, 9) == "0.33 (3 of 9)"
    assert of_episodes(1.0, 1) == "1.00 (1 of 1)"


def test_an_undefined_or_uncounted_rate_is_shown_as_such():
    assert of_episodes(math.nan, 0) == "-"
    assert of_episodes(None, 4) == "-"
    assert of_episodes(0.5, None) == "0.50"


def test_the_report_says_when_the_judge_verifies_besides_the_papers_rule():
    from services.improve.report import _verify_rule

    assert _verify_rule({"verify_every": 8}) == ", also asked to verify every 8 skill actions of a trial"
    assert _verify_rule({"verify_every": 0}) == ""
    assert _verify_rule({}) == ""  # a run recorded before the setting existed ran by the paper's rule
