"""Gemini through the google-genai client, images as inline parts; base URL overridable."""

from __future__ import annotations

from typing import Any

from services.judge.backends.model import (
    ChatModel,
    ModelRequestError,
    ModelTransientError,
    encode_image,
    is_retryable_status,
)
from services.judge.prompt import Prompt


class GeminiChat(ChatModel):
    """``generate_content`` with a system instruction, the prompt text and one inline part per image.

    ``json_mode`` sets ``response_mime_type="application/json"``. ``base_url`` None is Google's
    endpoint; any other (a proxy, a loopback test server) goes through ``http_options``.
    """

    api = "gemini"

    def __init__(self, model: str, api_key: str, base_url: str | None = None, timeout_s: float = 60.0,
                 json_mode: bool = True, temperature: float | None = 0.0, image_format: str = "png"):
        from google import genai  # deferred: only this backend needs the library
        from google.genai import errors, types

        if not api_key:
            raise ValueError("the gemini backend needs an API key (see --api-key-env)")
        self._errors, self._types = errors, types
        self.model = model
        self.base_url = base_url
        self.json_mode, self.temperature, self.image_format = json_mode, temperature, image_format
        # attempts=1: the library neither retries nor sleeps on its own; ModelJudge owns the budget.
        options = types.HttpOptions(base_url=base_url or None, timeout=int(timeout_s * 1000),
                                    retry_options=types.HttpRetryOptions(attempts=1))
        self.client = genai.Client(api_key=api_key, http_options=options)

    def generate(self, prompt: Prompt) -> str:
        types, errors = self._types, self._errors
        parts = [types.Part.from_text(text=prompt.text)]
        for _name, image in prompt.images:
            data, mime = encode_image(image, self.image_format)
            parts.append(types.Part.from_bytes(data=data, mime_type=mime))
        config = types.GenerateContentConfig(
            system_instruction=prompt.system, temperature=self.temperature,
            response_mime_type="application/json" if self.json_mode else None,
            automatic_function_calling=types.AutomaticFunctionCallingConfig(disable=True),  # no tools here
        )
        try:
            response = self.client.models.generate_content(
                model=self.model, contents=[types.Content(role="user", parts=parts)], config=config)
        except errors.APIError as exc:
            message = f"HTTP {exc.code}: {exc.message or exc.status}"
            if exc.code is not None and is_retryable_status(int(exc.code)):
                raise ModelTransientError(message) from exc
            raise ModelRequestError(message) from exc
        except Exception as exc:  # timeouts and lost connections arrive as the HTTP library's own types
            raise ModelTransientError(f"{type(exc).__name__}: {exc}") from exc
        try:
            return response.text or ""
        except ValueError:  # a candidate without text parts
            return ""

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "base_url": self.base_url or "(Google's endpoint)"}

    def close(self) -> None:
        self.client.close()
