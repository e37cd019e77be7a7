"""The judge service seen from a caller: the same :class:`JudgeBackend` interface, over the bus.

The shooter holds a :class:`JudgeBackend`; a local backend (``SimTruthJudge`` on an in-process
sim) and :class:`JudgeClient` (the judge service elsewhere) are interchangeable. Unlike a local
model backend, the remote one can fail for infrastructure reasons, and says so with the bus's
typed errors: ``ServiceUnavailable`` (no judge running), ``RequestTimeout`` (judge silent for
``timeout`` s) and ``RemoteError`` (the judge's handler raised: a malformed request, or the
sim-truth judge's sim is missing -- ``kind`` says which).
"""

from __future__ import annotations

from typing import Any

from services.judge.backends.base import JudgeBackend
from shared.bus import Bus, Client
from shared.messages import JUDGE_QUESTIONS, JudgeRequest, JudgeVerdict

# A model judge may take (retries + 1) x its request timeout plus backoff: wait well beyond one call.
DEFAULT_TIMEOUT_S = 300.0


class JudgeClient(JudgeBackend):
    """``ask(request) -> JudgeVerdict`` answered by the judge service of ``bus``'s run."""

    name = "remote"

    def __init__(self, bus: Bus, timeout: float = DEFAULT_TIMEOUT_S):
        self.timeout = timeout
        self._clients: dict[str, Client] = {
            question: bus.client(bus.keys.judge(question), JudgeVerdict, "judge", timeout)
            for question in JUDGE_QUESTIONS
        }

    def wait_available(self, timeout: float) -> bool:
        """Whether a judge service serves every question within ``timeout`` seconds."""
        return all(client.wait_available(timeout) for client in self._clients.values())

    def ask(self, request: JudgeRequest) -> JudgeVerdict:
        return self._clients[request.question].call(request)

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "timeout_s": self.timeout}

    def close(self) -> None:
        for client in self._clients.values():
            client.close()
