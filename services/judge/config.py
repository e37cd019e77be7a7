"""Settings of the judge."""

from __future__ import annotations

import dataclasses

from services.judge.backends.model import IMAGE_FORMATS
from services.judge.backends.sim_truth import ErrorRates
from shared.service import ServiceConfig, option

BACKENDS = ("sim-truth", "openai", "gemini")
DEFAULT_MODELS = {"openai": "gpt-4o", "gemini": "gemini-2.5-pro"}
DEFAULT_KEY_ENVS = {"openai": "OPENAI_API_KEY", "gemini": "GEMINI_API_KEY"}


@dataclasses.dataclass(frozen=True)
class JudgeConfig(ServiceConfig):
    """The judge: selects the stage and skill to repair, verifies repairs, checks task completion."""

    backend: str = option("sim-truth", "sim-truth (the sim's privileged state), openai (any OpenAI-compatible "
                                       "chat-completions endpoint) or gemini")
    model: str = option("", "model name; empty: gpt-4o for openai, gemini-2.5-pro for gemini")
    base_url: str = option("", "API base URL (e.g. http://localhost:8000/v1 for vLLM); empty: OPENAI_BASE_URL "
                               "or the provider's endpoint")
    api_key_env: str = option("", "name of the environment variable holding the API key; empty: OPENAI_API_KEY "
                                  "or GEMINI_API_KEY (the key itself is never logged)")
    timeout_s: float = option(60.0, "seconds one model request may take before it counts as failed")
    retries: int = option(2, "model attempts after the first (invalid answers, 429/5xx, timeouts) before "
                             "answering safely")
    backoff_s: float = option(1.0, "pause before retrying a rate-limited or failed request; doubles per retry")
    json_mode: bool = option(True, "ask the API for a JSON-object reply (response_format / response_mime_type)")
    temperature: float = option(0.0, "sampling temperature; negative: leave it to the server")
    image_format: str = option("png", "how camera images are sent: png or jpeg")
    workers: int = option(4, "questions answered concurrently")
    seed: int = option(0, "seed of sim-truth's emulated errors")
    select_wrong_rate: float = option(0.0, "sim-truth: probability select names a wrong stage")
    select_skip_rate: float = option(0.0, "sim-truth: probability select says no repair is needed when one is")
    verify_flip_rate: float = option(0.0, "sim-truth: probability verify's answer is inverted")
    complete_flip_rate: float = option(0.0, "sim-truth: probability complete's answer is inverted")
    sim_timeout_s: float = option(5.0, "sim-truth: seconds to wait for a sim's privileged state")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backend not in BACKENDS:
            raise ValueError(f"backend {self.backend!r} must be one of {BACKENDS}")
        if self.timeout_s <= 0 or self.sim_timeout_s <= 0:
            raise ValueError("timeout_s and sim_timeout_s must be positive")
        if self.retries < 0 or self.backoff_s < 0:
            raise ValueError("retries and backoff_s must be >= 0")
        if self.image_format not in IMAGE_FORMATS:
            raise ValueError(f"image_format {self.image_format!r} must be one of {sorted(IMAGE_FORMATS)}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        self.error_rates()  # validates the rates

    def error_rates(self) -> ErrorRates:
        return ErrorRates(select_wrong=self.select_wrong_rate, select_skip=self.select_skip_rate,
                          verify_flip=self.verify_flip_rate, complete_flip=self.complete_flip_rate)

    @property
    def model_name(self) -> str:
        return self.model or DEFAULT_MODELS.get(self.backend, "")

    @property
    def key_env(self) -> str:
        return self.api_key_env or DEFAULT_KEY_ENVS.get(self.backend, "")
