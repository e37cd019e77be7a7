"""The judge's one fixed prompt template and the validating parser of its answers.

Integrity rule (paper §3, "Selecting the skill correction"): the prompt's only inputs are the
task instruction, the task's stages (with each stage's designated skill, task structure from
:mod:`services.judge.designation`), the skill library's names and text descriptions, and the
current camera images. Nothing else of the request or of the scene reaches the model -- no
object poses, no predicates, no robot id -- and the same template serves every task.

``render_prompt`` builds the text and lists the images to attach (as images, never as text);
``parse_answer`` turns the model's reply into a :class:`JudgeVerdict` or raises
:class:`InvalidAnswer` saying exactly what is wrong, so a retry can tell the model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from services.judge.designation import designated_skills
from shared.messages import JudgeRequest, JudgeVerdict

SYSTEM_PROMPT = (
    "You are the judge of an autonomous robot-learning loop. You look at camera images of a robot's "
    "workspace and answer questions about the task's progress. You reply with a single JSON object "
    "that follows the schema you are given, and nothing else."
)

TEMPLATE = """\
A robot is carrying out a task made of ordered stages. Each stage has a designated skill from \
the robot's skill library that achieves it. Judge the scene as it is now, from the attached \
camera images only.

Task instruction: {instruction}

Stages, in order (index: name, designated skill):
{stages}

Skill library (name: description):
{skills}

Camera images, attached in this order: {cameras}

Question: {question}

Reply with one JSON object and nothing else, following this JSON schema:
{schema}
"""

RETRY_NOTE = "\n\nYour previous reply was not valid: {error}\nReply again with only the JSON object."

QUESTIONS = {
    "select": (
        "Which stage needs repair now? Name the earliest stage, in the order above, that is not "
        "achieved in the images, and the skill to repair it with (its designated skill where one is "
        "given). If every stage is achieved, answer that no repair is needed (needs_repair false, "
        "stage and skill null)."
    ),
    "verify": (
        "The skill '{skill}' was just used to repair stage {stage} ({stage_name}). Was the stage "
        "repaired? Answer true only if the images show that stage achieved now."
    ),
    "complete": "Is the whole task complete? Answer true only if the images show every stage achieved.",
}

ANSWER_KEY = {"select": "needs_repair", "verify": "repaired", "complete": "complete"}


class InvalidAnswer(ValueError):
    """The model's reply does not follow the question's schema; the message says why."""


@dataclass(frozen=True)
class Prompt:
    """What a model backend sends: a system text, a user text and the images to attach in order."""

    system: str
    text: str
    images: tuple[tuple[str, np.ndarray], ...]  # (camera name, uint8 H x W x 3 RGB)


def answer_schema(request: JudgeRequest) -> dict[str, Any]:
    """The JSON schema the reply to ``request`` must follow."""
    key = ANSWER_KEY[request.question]
    properties: dict[str, Any] = {key: {"type": "boolean"}}
    if request.question == "select":
        properties["stage"] = {"type": ["integer", "null"], "minimum": 0, "maximum": len(request.stages) - 1,
                               "description": "index of the stage to repair; null when no repair is needed"}
        properties["skill"] = {"enum": [s.name for s in request.skills] + [None],
                               "description": "skill to repair the stage with; null when no repair is needed"}
    properties["reason"] = {"type": "string", "description": "one sentence: what in the images decided it"}
    return {"type": "object", "properties": properties, "required": list(properties)}


def _question_text(request: JudgeRequest) -> str:
    if request.question != "verify":
        return QUESTIONS[request.question]
    return QUESTIONS["verify"].format(skill=request.skill, stage=request.stage,
                                      stage_name=request.stages[request.stage])


def render_prompt(request: JudgeRequest, previous_error: str | None = None) -> Prompt:
    """The fixed template filled with the request's allowed inputs; ``previous_error`` adds a retry note.

    Expects a request that passed :func:`services.judge.backends.base.check_request`.
    """
    designated = designated_skills(request.stages, (s.name for s in request.skills))
    stages = "\n".join(f"{i}: {name}, {skill or 'none in the library'}"
                       for i, (name, skill) in enumerate(zip(request.stages, designated, strict=True)))
    skills = "\n".join(f"- {s.name}: {s.description}" for s in request.skills) or "(empty)"
    cameras = sorted(request.cameras)
    text = TEMPLATE.format(
        instruction=request.instruction, stages=stages, skills=skills,
        cameras=", ".join(cameras) if cameras else "(no images)", question=_question_text(request),
        schema=json.dumps(answer_schema(request), indent=2),
    )
    if previous_error:
        text += RETRY_NOTE.format(error=previous_error)
    return Prompt(system=SYSTEM_PROMPT, text=text,
                  images=tuple((name, request.cameras[name]) for name in cameras))


def _json_object(text: str) -> dict[str, Any]:
    body = text.strip()
    if body.startswith("```"):  # models often fence JSON even when told not to; the content still counts
        body = body.strip("`").strip()
        if body.lower().startswith("json"):
            body = body[4:]
    try:
        value = json.loads(body)
    except json.JSONDecodeError as exc:
        raise InvalidAnswer(f"reply is not JSON ({exc.msg} at position {exc.pos}): {text[:200]!r}") from None
    if not isinstance(value, dict):
        raise InvalidAnswer(f"reply is a JSON {type(value).__name__}, not an object")
    return value


def _field(answer: dict[str, Any], key: str, kinds: tuple[type, ...], nullable: bool = False) -> Any:
    if key not in answer:
        raise InvalidAnswer(f"reply lacks the required key {key!r}")
    value = answer[key]
    if value is None and nullable:
        return None
    # bool is an int in Python; a JSON true is never a valid stage index
    if not isinstance(value, kinds) or (bool not in kinds and isinstance(value, bool)):
        names = " or ".join(k.__name__ for k in kinds) + (" or null" if nullable else "")
        raise InvalidAnswer(f"{key!r} must be {names}, got {json.dumps(value)[:80]}")
    return value


def parse_answer(request: JudgeRequest, text: str, backend: str) -> JudgeVerdict:
    """The verdict in the model's ``text`` reply to ``request``; raises :class:`InvalidAnswer` otherwise.

    Checks: a JSON object (a Markdown code fence around it is tolerated), the question's keys with
    the right types (unknown extra keys are ignored), and for ``select`` a stage index in range, a
    skill from the library, the stage's designated skill where the task defines one, and null
    stage and skill when no repair is needed.
    """
    answer = _json_object(text)
    decided = _field(answer, ANSWER_KEY[request.question], (bool,))
    reason = _field(answer, "reason", (str,))
    if request.question == "verify":
        return JudgeVerdict(question="verify", answer=decided, stage=request.stage, skill=request.skill,
                            reason=reason, backend=backend)
    if request.question == "complete":
        return JudgeVerdict(question="complete", answer=decided, reason=reason, backend=backend)
    stage = _field(answer, "stage", (int,), nullable=True)
    skill = _field(answer, "skill", (str,), nullable=True)
    if not decided:
        if stage is not None or skill is not None:
            raise InvalidAnswer("needs_repair is false, so stage and skill must be null")
        return JudgeVerdict(question="select", answer=False, reason=reason, backend=backend)
    if stage is None or skill is None:
        raise InvalidAnswer("needs_repair is true, so stage and skill must be given")
    if not 0 <= stage < len(request.stages):
        raise InvalidAnswer(f"stage {stage} is out of range: the task has stages 0-{len(request.stages) - 1}")
    library = [s.name for s in request.skills]
    if skill not in library:
        raise InvalidAnswer(f"skill {skill!r} is not in the library {library}")
    designated = designated_skills(request.stages, library)[stage]
    if designated is not None and skill != designated:
        raise InvalidAnswer(f"stage {stage} ({request.stages[stage]}) is repaired by its designated skill "
                            f"{designated!r}, not {skill!r}")
    return JudgeVerdict(question="select", answer=True, stage=stage, skill=skill, reason=reason, backend=backend)
