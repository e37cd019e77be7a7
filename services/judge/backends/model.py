"""Foundation-model judges: one chat call per attempt, validated answers, retries, a safe fallback.

A :class:`ChatModel` adapts one API (OpenAI-compatible chat completions, Gemini) to "send this
:class:`Prompt`, get the reply text", translating the library's failures into two kinds:
:class:`ModelTransientError` (rate limit, server error, timeout, lost connection: worth another
try after a pause) and :class:`ModelRequestError` (any other refusal: bad key, unknown model,
unsupported option; retrying cannot help). :class:`ModelJudge` is the retry wrapper all model
backends share and the only thing the service calls.
"""

from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from services.judge.backends.base import JudgeBackend, check_request, safe_verdict
from services.judge.prompt import InvalidAnswer, Prompt, parse_answer, render_prompt
from shared.messages import JudgeRequest, JudgeVerdict

log = logging.getLogger("skillshot.judge")

IMAGE_FORMATS = {"png": ("image/png", ".png"), "jpeg": ("image/jpeg", ".jpg")}
RETRYABLE_STATUS = frozenset({408, 409, 429})  # plus every 5xx


class ModelTransientError(Exception):
    """The call failed in a way another try may not: 429, 5xx, timeout, connection lost."""

    def __init__(self, message: str, retry_after_s: float | None = None):
        super().__init__(message)
        self.retry_after_s = retry_after_s


class ModelRequestError(Exception):
    """The API refused the request for good (4xx other than 408/409/429); retrying cannot help."""


def is_retryable_status(status: int) -> bool:
    return status in RETRYABLE_STATUS or status >= 500


def retry_after_seconds(headers: Any) -> float | None:
    """The ``Retry-After`` header in seconds, if a server sent a numeric one."""
    try:
        value = headers.get("retry-after") if headers is not None else None
        return None if value is None else max(0.0, float(value))
    except (TypeError, ValueError):
        return None


def encode_image(image: np.ndarray, image_format: str = "png") -> tuple[bytes, str]:
    """(encoded bytes, MIME type) of an RGB uint8 image."""
    mime, extension = IMAGE_FORMATS[image_format]
    ok, buffer = cv2.imencode(extension, cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"could not encode a {image.shape} image as {image_format}")
    return buffer.tobytes(), mime


class ChatModel(ABC):
    """One multimodal model behind an API.

    Contract: :meth:`generate` sends the prompt's system text, user text and images (attached as
    images, in order) and returns the reply text (possibly empty or garbage: the caller
    validates it). It raises only :class:`ModelTransientError` or :class:`ModelRequestError`,
    makes exactly one HTTP attempt (the client library's own retries are off: :class:`ModelJudge`
    owns the budget) and gives up after its configured timeout.
    """

    api: str = ""  # backend name: "openai", "gemini"
    model: str = ""

    @abstractmethod
    def generate(self, prompt: Prompt) -> str:
        """The model's reply text to ``prompt``."""

    def describe(self) -> dict[str, Any]:
        return {"backend": self.api, "model": self.model}

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the HTTP client."""


@dataclass(frozen=True)
class RetryPolicy:
    """How hard :class:`ModelJudge` tries before answering safely."""

    retries: int = 2  # attempts after the first, for invalid answers and transient errors alike
    backoff_s: float = 1.0  # pause before retrying a transient error; doubles per retry
    max_backoff_s: float = 30.0  # cap on one pause, a server's Retry-After included

    def __post_init__(self) -> None:
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        if self.backoff_s < 0 or self.max_backoff_s < 0:
            raise ValueError("backoff_s and max_backoff_s must be >= 0")

    def pause(self, retry_index: int, retry_after_s: float | None) -> float:
        wanted = retry_after_s if retry_after_s is not None else self.backoff_s * 2 ** retry_index
        return min(wanted, self.max_backoff_s)


class ModelJudge(JudgeBackend):
    """A :class:`JudgeBackend` over a :class:`ChatModel` with validation, retries and a safe fallback.

    Each attempt renders the fixed prompt (after an invalid answer, with a note saying what was
    wrong), calls the model and parses the reply. Invalid answers are retried at once, transient
    API errors after a backoff, request errors not at all. When the budget is spent the verdict
    is :func:`safe_verdict` with every failure in its reason, and a warning is logged.
    Worst-case time: ``(retries + 1) * timeout + sum of pauses``.
    """

    def __init__(self, model: ChatModel, policy: RetryPolicy | None = None,
                 sleep: Callable[[float], None] = time.sleep):
        self.model = model
        self.policy = policy or RetryPolicy()
        self.name = model.api
        self._sleep = sleep

    def ask(self, request: JudgeRequest) -> JudgeVerdict:
        check_request(request)
        failures: list[str] = []
        previous_error: str | None = None
        attempts = self.policy.retries + 1
        for attempt in range(attempts):
            retry_after: float | None = None
            try:
                text = self.model.generate(render_prompt(request, previous_error))
                return parse_answer(request, text, backend=self.name)
            except InvalidAnswer as exc:
                previous_error = str(exc)
                failures.append(f"attempt {attempt + 1}: invalid answer: {exc}")
                continue
            except ModelTransientError as exc:
                failures.append(f"attempt {attempt + 1}: {exc}")
                retry_after = exc.retry_after_s
            except ModelRequestError as exc:
                failures.append(f"attempt {attempt + 1}: request refused: {exc}")
                break
            except Exception as exc:  # a library bug must not reach the shooter as a crash
                log.exception("%s judge: unexpected error from the model client", self.name)
                failures.append(f"attempt {attempt + 1}: unexpected {type(exc).__name__}: {exc}")
                break
            if attempt + 1 < attempts:
                self._sleep(self.policy.pause(attempt, retry_after))
        reason = f"no valid answer from {self.name} model {self.model.model!r}: " + "; ".join(failures)
        log.warning("%s question on robot %s answered safely: %s", request.question, request.robot_id, reason)
        return safe_verdict(request, self.name, reason)

    def describe(self) -> dict[str, Any]:
        return {**self.model.describe(), "retries": self.policy.retries}

    def close(self) -> None:
        self.model.close()
