"""The fixed prompt carries only the allowed inputs; the parser accepts exactly the valid answers."""

from __future__ import annotations

import json

import pytest
from judge_helpers import PRIMITIVE_SKILLS, STACK3_STAGES, camera_images, stack3_request

from services.judge.backends import JudgeRequestError, check_request, safe_verdict
from services.judge.designation import designated_skills
from services.judge.prompt import TEMPLATE, InvalidAnswer, answer_schema, parse_answer, render_prompt
from shared.messages import SkillDescription
from sim.env import Env
from sim.tasks.stack3 import Stack3


def test_prompt_contains_the_allowed_inputs_and_attaches_images_as_images():
    request = stack3_request("select")
    prompt = render_prompt(request)
    assert request.instruction in prompt.text
    for i, stage in enumerate(STACK3_STAGES):
        assert f"{i}: {stage}" in prompt.text
    for skill in PRIMITIVE_SKILLS:
        assert f"- {skill.name}: {skill.description}" in prompt.text
    assert [name for name, _ in prompt.images] == ["front", "wrist"]
    for name, image in prompt.images:
        assert image is request.cameras[name]
    assert "front, wrist" in prompt.text  # the order the images are attached in
    assert '"needs_repair"' in prompt.text  # the schema is in the prompt


def test_prompt_text_is_a_function_of_the_allowed_inputs_only():
    """Change what the judge must not see (robot id, the scene, pixel values): the text stays identical."""
    base = render_prompt(stack3_request("select", robot_id="r0", cameras=camera_images(seed=0))).text
    other = render_prompt(stack3_request("select", robot_id="robot-secret-7", cameras=camera_images(seed=9))).text
    assert other == base
    # ...while every allowed input shows up
    changed = stack3_request("select", skills=(SkillDescription(name="pick", description="lift it"),))
    assert "- pick: lift it" in render_prompt(changed).text


def test_prompt_has_no_privileged_state():
    env = Env("stack3", cameras=())
    env.reset(seed=1)
    state = env.privileged_state()
    objects = env.task.objects_state()
    env.close()
    text = render_prompt(stack3_request("select")).text.lower()
    for word in ("predicate", "pose", "progress", "failure", "object_dropped"):
        assert word not in text
    assert str(state["stage_predicates"]).lower() not in text
    for value in objects:
        assert f"{value:.3f}" not in text
    for stage in Stack3.stages:  # not even the task's stage descriptions: they are not a judge input
        assert stage.description not in text


def test_one_template_serves_every_question():
    for question in ("select", "verify", "complete"):
        kwargs = {"stage": 1, "skill": "place"} if question == "verify" else {}
        rendered = render_prompt(stack3_request(question, **kwargs)).text
        assert rendered.startswith(TEMPLATE.split("{instruction}")[0])


def test_the_designated_skill_comes_from_the_task_structure():
    assert designated_skills(STACK3_STAGES, ["pick", "place"]) == ("pick", "place", "pick", "place")
    assert designated_skills(STACK3_STAGES, ["pick_red", "pick"]) == ("pick_red", None, "pick", None)
    assert designated_skills(("a", "b"), ["pick"]) == (None, None)  # an unknown task: no designation
    text = render_prompt(stack3_request("complete")).text
    assert "1: place_red_on_green, place" in text


def test_verify_prompt_names_the_stage_and_skill():
    text = render_prompt(stack3_request("verify", stage=2, skill="pick")).text
    assert "stage 2 (pick_blue)" in text and "'pick'" in text
    assert '"repaired"' in text


def test_a_retry_tells_the_model_what_was_wrong():
    text = render_prompt(stack3_request("complete"), previous_error="reply is not JSON").text
    assert text.endswith("Your previous reply was not valid: reply is not JSON\nReply again with only the JSON object.")


def reply(**fields) -> str:
    return json.dumps({"reason": "the red cube is still on the table", **fields})


@pytest.mark.parametrize("text,expected", [
    (reply(needs_repair=True, stage=0, skill="pick"), (True, 0, "pick")),
    (reply(needs_repair=True, stage=3, skill="place"), (True, 3, "place")),
    (reply(needs_repair=False, stage=None, skill=None), (False, None, None)),
    ("```json\n" + reply(needs_repair=True, stage=2, skill="pick") + "\n```", (True, 2, "pick")),
    (reply(needs_repair=True, stage=0, skill="pick", confidence=0.9), (True, 0, "pick")),  # extras ignored
])
def test_valid_select_answers(text, expected):
    verdict = parse_answer(stack3_request("select"), text, backend="openai")
    assert (verdict.answer, verdict.stage, verdict.skill) == expected
    assert verdict.backend == "openai" and not verdict.safe_default and verdict.reason


def test_valid_verify_and_complete_answers():
    verdict = parse_answer(stack3_request("verify", stage=1, skill="place"), reply(repaired=True), "gemini")
    assert (verdict.question, verdict.answer, verdict.stage, verdict.skill) == ("verify", True, 1, "place")
    verdict = parse_answer(stack3_request("complete"), reply(complete=False), "gemini")
    assert (verdict.question, verdict.answer, verdict.stage) == ("complete", False, None)


@pytest.mark.parametrize("question,text,problem", [
    ("select", "the red cube needs picking", "not JSON"),
    ("select", "", "not JSON"),
    ("select", "[1, 2]", "not an object"),
    ("select", reply(stage=0, skill="pick"), "lacks the required key 'needs_repair'"),
    ("select", json.dumps({"needs_repair": True, "stage": 0, "skill": "pick"}), "'reason'"),
    ("select", reply(needs_repair="yes", stage=0, skill="pick"), "'needs_repair' must be bool"),
    ("select", reply(needs_repair=True, stage="0", skill="pick"), "'stage' must be int"),
    ("select", reply(needs_repair=True, stage=1.0, skill="place"), "'stage' must be int"),
    ("select", reply(needs_repair=True, stage=True, skill="pick"), "'stage' must be int"),
    ("select", reply(needs_repair=True, stage=4, skill="pick"), "out of range"),
    ("select", reply(needs_repair=True, stage=-1, skill="pick"), "out of range"),
    ("select", reply(needs_repair=True, stage=0, skill="grasp"), "not in the library"),
    ("select", reply(needs_repair=True, stage=0, skill="place"), "designated skill 'pick'"),
    ("select", reply(needs_repair=True, stage=None, skill=None), "must be given"),
    ("select", reply(needs_repair=False, stage=0, skill="pick"), "must be null"),
    ("verify", reply(repaired=1), "'repaired' must be bool"),
    ("complete", reply(done=True), "lacks the required key 'complete'"),
])
def test_invalid_answers_raise_a_clear_error(question, text, problem):
    kwargs = {"stage": 0, "skill": "pick"} if question == "verify" else {}
    with pytest.raises(InvalidAnswer, match=problem.replace("(", r"\(").replace("[", r"\[")):
        parse_answer(stack3_request(question, **kwargs), text, backend="openai")


def test_schema_lists_the_library_and_the_stage_range():
    schema = answer_schema(stack3_request("select"))
    assert schema["properties"]["skill"]["enum"] == ["pick", "place", None]
    assert schema["properties"]["stage"]["maximum"] == 3
    assert set(schema["required"]) == {"needs_repair", "stage", "skill", "reason"}


def test_malformed_requests_are_refused_before_any_backend_runs():
    with pytest.raises(JudgeRequestError, match="needs the stage"):
        check_request(stack3_request("verify"))
    with pytest.raises(JudgeRequestError, match="out of range"):
        check_request(stack3_request("verify", stage=4, skill="pick"))
    with pytest.raises(JudgeRequestError, match="not in the request's library"):
        check_request(stack3_request("verify", stage=0, skill="grasp"))
    duplicate = PRIMITIVE_SKILLS + (SkillDescription(name="pick", description="again"),)
    with pytest.raises(JudgeRequestError, match="unique"):
        check_request(stack3_request("select", skills=duplicate))


def test_safe_verdicts_reject_and_deny():
    verify = safe_verdict(stack3_request("verify", stage=1, skill="place"), "openai", "timeouts")
    assert (verify.answer, verify.stage, verify.skill, verify.safe_default) == (False, 1, "place", True)
    for question in ("select", "complete"):
        verdict = safe_verdict(stack3_request(question), "openai", "garbage")
        assert (verdict.answer, verdict.stage, verdict.skill, verdict.safe_default) == (False, None, None, True)
