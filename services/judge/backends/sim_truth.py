"""The sim-truth judge: answers from the sim's privileged ground truth, optionally with emulated errors.

This is the default judge of experiments in simulation and the reference the audits compare a
model judge against (paper Table 2). It reads the robot's ``state`` (stage predicates, success)
through an injected ``state_of(robot_id) -> dict`` -- over the bus in the service, straight
from an in-process ``Env`` / ``SimRobot`` in tests -- and never looks at the images.

* select: the first stage whose predicate is false needs repair, with its designated skill;
  every predicate true: no repair needed.
* verify: the requested stage's predicate holds now.
* complete: the task's success flag.

:class:`ErrorRates` turns it into a fallible judge, seeded, so experiments can ask how the loop
copes with a model of a given accuracy. An emulated error is marked in the verdict's reason.
If the sim cannot be reached the judge raises :class:`SimStateUnavailable` (the caller sees a
``RemoteError`` naming the missing sim) rather than inventing a safe verdict: a missing sim is an
infrastructure failure the shooter must end the rollout for, not a model's judgement.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from services.judge.backends.base import JudgeBackend, JudgeRequestError, check_request
from services.judge.designation import designated_skills
from services.serving.noise import EpisodeRef, EpisodeStreams
from shared.messages import JudgeRequest, JudgeVerdict

StateOf = Callable[[str], dict[str, Any]]


class SimStateUnavailable(RuntimeError):
    """The robot's privileged state could not be read (its sim is missing, silent or failed)."""


@dataclass(frozen=True)
class ErrorRates:
    """Probabilities of emulated mistakes, each in [0, 1]."""

    select_wrong: float = 0.0  # select names another stage (any stage when none needs repair)
    select_skip: float = 0.0  # select says "no repair needed" although a stage needs one
    verify_flip: float = 0.0  # verify's answer is inverted
    complete_flip: float = 0.0  # complete's answer is inverted

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"error rate {name} must be within [0, 1], got {value}")


class SimTruthJudge(JudgeBackend):
    """Ground-truth judge over ``state_of``; see the module docstring."""

    name = "sim-truth"

    def __init__(self, state_of: StateOf, rates: ErrorRates | None = None, seed: int = 0):
        self.state_of = state_of
        self.rates = rates or ErrorRates()
        self.seed = seed
        # Robots side by side ask in an order that is a race: each episode draws from its own stream.
        self._streams = EpisodeStreams(seed)

    def _draws(self, request: JudgeRequest, state: dict[str, Any]) -> np.ndarray:
        """Three uniform draws per question, whatever is asked, so an episode's draws depend only on its seed
        and the order of its own questions."""
        ref = EpisodeRef(request.robot_id, int(state.get("episode", -1)), int(state.get("seed", -1)))
        return self._streams.uniform(ref, 3)

    def _state(self, request: JudgeRequest) -> dict[str, Any]:
        try:
            state = self.state_of(request.robot_id)
        except Exception as exc:
            raise SimStateUnavailable(
                f"sim-truth judge cannot read robot {request.robot_id!r}'s privileged state: {exc}") from exc
        if list(state["stages"]) != list(request.stages):
            raise JudgeRequestError(f"the request's stages {list(request.stages)} are not the task stages of "
                                    f"robot {request.robot_id!r}: {list(state['stages'])}")
        return state

    def ask(self, request: JudgeRequest) -> JudgeVerdict:
        check_request(request)
        state = self._state(request)
        draws = self._draws(request, state)
        if request.question == "complete":
            truth = bool(state["success"])
            flipped = draws[0] < self.rates.complete_flip
            reason = "every stage predicate holds" if truth else "the task's success predicate is false"
            return self._verdict(request, truth != flipped, reason, flipped)
        predicates = [bool(p) for p in state["stage_predicates"]]
        if request.question == "verify":
            truth = predicates[request.stage]
            flipped = draws[0] < self.rates.verify_flip
            reason = f"stage {request.stage} ({request.stages[request.stage]}) predicate is {truth}"
            return self._verdict(request, truth != flipped, reason, flipped)
        return self._select(request, predicates, draws)

    def _select(self, request: JudgeRequest, predicates: list[bool], draws: np.ndarray) -> JudgeVerdict:
        n = len(predicates)
        needing = next((i for i, done in enumerate(predicates) if not done), None)
        truth = (f"stage {needing} ({request.stages[needing]}) is the first whose predicate is false"
                 if needing is not None else "every stage predicate holds")
        if needing is not None and draws[0] < self.rates.select_skip:
            return self._verdict(request, False, truth, emulated=True)
        stage, emulated = needing, False
        if draws[1] < self.rates.select_wrong and (needing is None or n > 1):
            others = [i for i in range(n) if i != needing]
            stage, emulated = others[int(draws[2] * len(others))], True
        if stage is None:
            return self._verdict(request, False, truth, emulated)
        skill = designated_skills(request.stages, (s.name for s in request.skills))[stage]
        if skill is None:
            raise JudgeRequestError(f"stage {stage} ({request.stages[stage]}) needs repair but the request's "
                                    f"skill library {[s.name for s in request.skills]} has no skill for it")
        return self._verdict(request, True, truth, emulated, stage=stage, skill=skill)

    def _verdict(self, request: JudgeRequest, answer: bool, reason: str, emulated: bool,
                 stage: int | None = None, skill: str | None = None) -> JudgeVerdict:
        if request.question == "verify":
            stage, skill = request.stage, request.skill
        if emulated:
            reason = f"emulated error (truth: {reason})"
        return JudgeVerdict(question=request.question, answer=answer, stage=stage, skill=skill,
                            reason=reason, backend=self.name)

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "error_rates": vars(self.rates), "seed": self.seed}
