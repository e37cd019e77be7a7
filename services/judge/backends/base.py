"""The judge backend interface, request checks shared by every backend, and the safe verdict."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

from shared.messages import JudgeRequest, JudgeVerdict


class JudgeRequestError(ValueError):
    """The request itself is malformed (a caller bug, not a model failure): no backend can answer it."""


class JudgeBackend(ABC):
    """Answers the judge's three questions.

    Contract of :meth:`ask`:

    * The verdict's ``question`` is the request's. ``select``: ``answer`` True means a repair is
      needed, with ``stage`` (0-based index into ``request.stages``) and ``skill`` (a name in
      ``request.skills``) set; False means no repair is needed, stage and skill None.
      ``verify``: True means ``request.stage`` was repaired by ``request.skill`` (both echoed in
      the verdict). ``complete``: True means the task is done.
    * A model's misbehaviour (unparseable or invalid answers, rate limits, server errors,
      timeouts) never raises: after the retry budget the verdict is :func:`safe_verdict` (repair
      rejected, task not complete, no repair selected) with ``safe_default`` True, and logged.
    * A malformed request raises :class:`JudgeRequestError`; an infrastructure failure the
      backend cannot hide without lying (the sim-truth judge's sim is gone) raises a clear error.
    * Thread-safe: the service calls it from several worker threads at once.
    """

    name: str = ""

    @abstractmethod
    def ask(self, request: JudgeRequest) -> JudgeVerdict:
        """The verdict on ``request`` (see the class docstring)."""

    def describe(self) -> dict[str, Any]:
        """JSON-like facts for the service's ``info`` (backend, model; never a credential)."""
        return {"backend": self.name}

    def close(self) -> None:  # noqa: B027 - optional hook, most backends hold nothing to release
        """Release connections."""


def check_request(request: JudgeRequest) -> None:
    """Raise :class:`JudgeRequestError` unless every backend can answer ``request``."""
    if not request.stages:
        raise JudgeRequestError("the request names no stages")
    names = [s.name for s in request.skills]
    if len(set(names)) != len(names):
        raise JudgeRequestError(f"skill names must be unique, got {names}")
    if request.question == "verify":
        if request.stage is None or request.skill is None:
            raise JudgeRequestError("a verify request needs the stage being repaired and the skill shot")
        if request.stage >= len(request.stages):
            raise JudgeRequestError(f"stage {request.stage} is out of range for {len(request.stages)} stages")
        if request.skill not in names:
            raise JudgeRequestError(f"skill {request.skill!r} is not in the request's library {names}")


def safe_verdict(request: JudgeRequest, backend: str, reason: str) -> JudgeVerdict:
    """The answer that can do no harm: reject the repair, task not complete, select no repair."""
    if request.question == "verify":
        return JudgeVerdict(question="verify", answer=False, stage=request.stage, skill=request.skill,
                            reason=reason, backend=backend, safe_default=True)
    return JudgeVerdict(question=request.question, answer=False, reason=reason, backend=backend, safe_default=True)
