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


def test_a_run_on_several_robots_says_so_and_times_one_robots_actions():
    from services.improve.report import _robots, _timing_table

    initial = {"round": "initial"}
    assert _robots([initial, {"round": 0, "robots": 2}, {"round": 1, "robots": 2}]) == \
        " on 2 robots side by side (control rates are per robot)"
    assert _robots([initial, {"round": 0, "robots": 1}]) == "" and _robots([initial, {"round": 0}]) == ""
    assert _robots([initial, {"round": 0, "robots": 2}, {"round": 1, "robots": 1}]) == \
        " on several robots side by side (round 0: 2, round 1: 1; control rates are per robot)"
    timings = {"policy": 0.5, "critic": 1.0, "skills": 0.5, "judge": 0.1, "robot": 4.0, "audit": 0.0, "events": 0.0}
    two_robots = {"round": 0, "steps": 1000, "collect_s": 4.0, "control_hz": 125.0, "timings_s": timings}
    line = _timing_table([two_robots])[-1]
    assert line.startswith("| 0 | 0.50 | 1.00 |") and line.endswith("| 8.00 |")  # 1 / 125 Hz, not 4 s / 1000
    before = {**two_robots, "control_hz": None}  # a round recorded without a rate
    assert _timing_table([before])[-1].endswith("| 4.00 |")
