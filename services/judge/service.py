"""The judge service: ``JudgeRequest -> JudgeVerdict`` at ``skillshot/<run>/srv/judge/<question>``.

Questions are answered on a worker pool, never on Zenoh's receive thread: a model call takes
seconds. The sim-truth backend reads each robot's privileged state through the sim's ``state``
query (``skillshot/<run>/robot/<id>/sim/state``); if that sim is missing the caller gets a
``RemoteError`` of kind ``SimStateUnavailable`` naming the robot and key within ``sim_timeout_s``.
"""

from __future__ import annotations

import functools
import logging
import os
import threading
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from services.judge.backends import (
    JudgeBackend,
    JudgeRequestError,
    ModelJudge,
    RetryPolicy,
    SimTruthJudge,
    StateOf,
)
from services.judge.config import JudgeConfig
from shared.bus import Bus, Client
from shared.messages import JUDGE_QUESTIONS, Command, JudgeRequest, JudgeVerdict, Reply
from shared.service import Service

log = logging.getLogger("skillshot.judge")


def build_backend(cfg: JudgeConfig, state_of: StateOf | None = None,
                  env: Mapping[str, str] | None = None) -> JudgeBackend:
    """The backend ``cfg`` names; ``state_of`` is required for sim-truth, ``env`` supplies the API key."""
    env = os.environ if env is None else env
    if cfg.backend == "sim-truth":
        if state_of is None:
            raise ValueError("the sim-truth backend needs a state_of(robot_id) callable")
        return SimTruthJudge(state_of, cfg.error_rates(), cfg.seed)
    api_key = env.get(cfg.key_env) or None
    options: dict[str, Any] = dict(
        model=cfg.model_name, api_key=api_key, base_url=cfg.base_url or None, timeout_s=cfg.timeout_s,
        json_mode=cfg.json_mode, temperature=cfg.temperature if cfg.temperature >= 0 else None,
        image_format=cfg.image_format,
    )
    if cfg.backend == "openai":
        from services.judge.backends.openai_chat import OpenAIChat

        if api_key is None:
            log.warning("%s is not set: sending no API key (fine for local vLLM / Ollama servers)", cfg.key_env)
        model = OpenAIChat(**options)
    else:
        from services.judge.backends.gemini_chat import GeminiChat

        if api_key is None:
            raise ValueError(f"the gemini backend needs its API key in ${cfg.key_env}")
        model = GeminiChat(**options)
    return ModelJudge(model, RetryPolicy(retries=cfg.retries, backoff_s=cfg.backoff_s))


class BusStates:
    """``state_of(robot_id)`` over the bus: one cached client per robot's sim ``state`` query."""

    def __init__(self, bus: Bus, timeout_s: float):
        self.bus, self.timeout_s = bus, timeout_s
        self._clients: dict[str, Client] = {}
        self._lock = threading.Lock()

    def __call__(self, robot_id: str) -> dict[str, Any]:
        with self._lock:
            client = self._clients.get(robot_id)
            if client is None:
                client = self.bus.client(self.bus.keys.sim(robot_id, "state"), Reply, "sim", self.timeout_s)
                self._clients[robot_id] = client
        return client.call(Command(name="state")).data


class JudgeService(Service):
    role = "judge"
    config: JudgeConfig

    def setup(self) -> None:
        cfg, bus = self.config, self.bus
        state_of = BusStates(bus, cfg.sim_timeout_s) if cfg.backend == "sim-truth" else None
        self.backend = build_backend(cfg, state_of)
        self.workers = ThreadPoolExecutor(max_workers=cfg.workers, thread_name_prefix="judge")
        for question in JUDGE_QUESTIONS:
            bus.serve(bus.keys.judge(question), functools.partial(self._answer, question), JudgeRequest, "judge",
                      executor=self.workers)
        log.info("judge backend: %s", self.backend.describe())

    def _answer(self, question: str, request: JudgeRequest) -> JudgeVerdict:
        if request.question != question:
            raise JudgeRequestError(f"a {request.question!r} request was sent to the judge's {question!r} key")
        verdict = self.backend.ask(request)
        log.info("%s robot=%s -> answer=%s stage=%s skill=%s safe_default=%s (%s)", request.question,
                 request.robot_id, verdict.answer, verdict.stage, verdict.skill, verdict.safe_default,
                 verdict.reason[:200])
        return verdict

    def describe(self) -> dict[str, Any]:
        return self.backend.describe()

    def close(self) -> None:
        self.workers.shutdown(wait=False, cancel_futures=True)
        self.backend.close()
