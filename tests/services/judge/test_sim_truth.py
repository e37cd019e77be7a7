"""The sim-truth judge against a real Stack-3 sim driven by its scripted expert, and its emulated errors."""

from __future__ import annotations

import numpy as np
import pytest
from judge_helpers import STACK3_STAGES, stack3_request

from services.judge.backends import ErrorRates, JudgeRequestError, SimStateUnavailable, SimTruthJudge
from shared.messages import SkillDescription
from sim.env import Env
from sim.experts.compose import TaskExpert
from sim.experts.rollout import run_task_demo


@pytest.fixture(scope="module")
def env():
    env = Env("stack3", cameras=())
    yield env
    env.close()


def judge_of(env: Env, **rates: float) -> SimTruthJudge:
    return SimTruthJudge(lambda robot_id: env.privileged_state(), ErrorRates(**rates), seed=0)


def advance_until(env: Env, stages_done: int, seed: int = 3) -> None:
    """Reset and let the expert act until the first ``stages_done`` stages hold."""
    env.reset(seed=seed)
    expert = TaskExpert(env.task, lambda: env.monitor.stage_index, np.random.default_rng(seed))
    while env.monitor.stage_index < stages_done:
        assert env.step_count < env.max_steps, "the expert did not get there"
        env.step(expert.act())


def ask(judge: SimTruthJudge, question: str, **kwargs):
    return judge.ask(stack3_request(question, **kwargs))


def test_fresh_scene_needs_the_first_stage(env):
    env.reset(seed=0)
    judge = judge_of(env)
    select = ask(judge, "select")
    assert (select.answer, select.stage, select.skill, select.backend) == (True, 0, "pick", "sim-truth")
    assert not select.safe_default and "pick_red" in select.reason
    assert not ask(judge, "complete").answer
    assert not ask(judge, "verify", stage=0, skill="pick").answer


def test_part_way_through_the_task(env):
    advance_until(env, 2)
    judge = judge_of(env)
    select = ask(judge, "select")
    assert (select.answer, select.stage, select.skill) == (True, 2, "pick")
    verify = ask(judge, "verify", stage=1, skill="place")
    assert (verify.answer, verify.stage, verify.skill) == (True, 1, "place")
    assert not ask(judge, "verify", stage=2, skill="pick").answer
    assert not ask(judge, "complete").answer


def test_a_finished_task_needs_no_repair(env):
    assert run_task_demo(env, seed=5)["success"]
    judge = judge_of(env)
    select = ask(judge, "select")
    assert (select.answer, select.stage, select.skill) == (False, None, None)
    assert ask(judge, "complete").answer
    assert ask(judge, "verify", stage=3, skill="place").answer


def test_per_stage_skills_are_designated_by_name(env):
    advance_until(env, 1)
    skills = tuple(SkillDescription(name=s, description=f"do {s}") for s in STACK3_STAGES)
    assert ask(judge_of(env), "select", skills=skills).skill == "place_red_on_green"


def test_a_library_without_the_needed_skill_is_a_clear_error(env):
    env.reset(seed=0)
    only_place = (SkillDescription(name="place", description="put it down"),)
    with pytest.raises(JudgeRequestError, match="no skill for it"):
        ask(judge_of(env), "select", skills=only_place)


def test_stages_of_another_task_are_refused(env):
    env.reset(seed=0)
    request = stack3_request("complete")
    wrong = type(request)(**{**vars(request), "stages": ("open_drawer", "place_tape", "close_drawer")})
    with pytest.raises(JudgeRequestError, match="not the task stages of robot 'r0'"):
        judge_of(env).ask(wrong)


def test_a_missing_sim_is_reported_not_hidden():
    def no_sim(robot_id: str) -> dict:
        raise TimeoutError("no reply")

    with pytest.raises(SimStateUnavailable, match="robot 'r7'.*no reply"):
        SimTruthJudge(no_sim).ask(stack3_request("complete", robot_id="r7"))


# --- emulated errors (a fixed ground truth: two stages done) ---------------------------------

TRUTH = {"stages": list(STACK3_STAGES), "stage_predicates": [True, True, False, False], "success": False}
N = 2000


def answers(rates: ErrorRates, question: str, seed: int = 0, **kwargs) -> list:
    judge = SimTruthJudge(lambda robot_id: TRUTH, rates, seed=seed)
    request = stack3_request(question, cameras={}, **kwargs)
    return [judge.ask(request) for _ in range(N)]


def rate(verdicts, wrong) -> float:
    return sum(1 for v in verdicts if wrong(v)) / len(verdicts)


def test_flip_rates_are_about_as_configured():
    verify = answers(ErrorRates(verify_flip=0.2), "verify", stage=1, skill="place")
    assert rate(verify, lambda v: not v.answer) == pytest.approx(0.2, abs=0.03)
    assert all("emulated error" in v.reason for v in verify if not v.answer)
    complete = answers(ErrorRates(complete_flip=0.1), "complete")
    assert rate(complete, lambda v: v.answer) == pytest.approx(0.1, abs=0.025)


def test_select_errors_are_about_as_configured():
    verdicts = answers(ErrorRates(select_wrong=0.3, select_skip=0.1), "select")
    skipped = rate(verdicts, lambda v: not v.answer)
    assert skipped == pytest.approx(0.1, abs=0.025)
    wrong = [v for v in verdicts if v.answer and v.stage != 2]
    assert len(wrong) / N == pytest.approx(0.9 * 0.3, abs=0.03)
    assert {v.stage for v in wrong} == {0, 1, 3}
    assert all(v.skill == ("pick" if v.stage % 2 == 0 else "place") for v in wrong)  # still designated
    assert all(not v.safe_default for v in verdicts)


def test_emulated_errors_are_seeded():
    def pattern(seed: int) -> list[bool]:
        return [v.answer for v in answers(ErrorRates(verify_flip=0.5), "verify", seed=seed, stage=0, skill="pick")]

    assert pattern(1) == pattern(1)
    assert pattern(1) != pattern(2)
    assert all(v.answer for v in answers(ErrorRates(), "verify", stage=0, skill="pick"))


def test_a_seeded_episodes_emulated_errors_depend_on_its_seed_alone():
    def verdicts(judge: SimTruthJudge, robot_id: str) -> list[bool]:
        request = stack3_request("verify", robot_id=robot_id, cameras={}, stage=0, skill="pick")
        return [judge.ask(request).answer for _ in range(40)]

    def judge_of(state: dict) -> SimTruthJudge:
        return SimTruthJudge(lambda robot_id: state, ErrorRates(verify_flip=0.5), seed=0)

    fresh = verdicts(judge_of({**TRUTH, "seed": 42, "episode": 0}), "r0")
    state = {**TRUTH, "seed": 41, "episode": 3}
    used = judge_of(state)
    other_seed = verdicts(used, "r1")  # an earlier episode, of another seed, on another robot
    state.update(seed=42, episode=4)
    assert verdicts(used, "r1") == fresh
    assert other_seed != fresh


def test_error_rates_are_validated():
    with pytest.raises(ValueError, match="verify_flip"):
        ErrorRates(verify_flip=1.5)
