"""Any OpenAI-compatible chat-completions endpoint with image inputs (OpenAI, vLLM, Ollama, ...)."""

from __future__ import annotations

import base64
from typing import Any

from services.judge.backends.model import (
    ChatModel,
    ModelRequestError,
    ModelTransientError,
    encode_image,
    is_retryable_status,
    retry_after_seconds,
)
from services.judge.prompt import Prompt

# Local servers (vLLM, Ollama) accept any key, but the client library insists on one.
PLACEHOLDER_KEY = "no-key"


class OpenAIChat(ChatModel):
    """Chat completions with images as base64 data URLs; ``json_mode`` asks for a JSON object reply.

    ``base_url`` None uses ``OPENAI_BASE_URL`` or OpenAI's own API (the client library decides).
    """

    api = "openai"

    def __init__(self, model: str, api_key: str | None, base_url: str | None = None, timeout_s: float = 60.0,
                 json_mode: bool = True, temperature: float | None = 0.0, image_format: str = "png"):
        import openai  # deferred: only this backend needs the library

        self._openai = openai
        self.model = model
        self.base_url = base_url
        self.json_mode, self.temperature, self.image_format = json_mode, temperature, image_format
        self.client = openai.OpenAI(api_key=api_key or PLACEHOLDER_KEY, base_url=base_url or None,
                                    timeout=timeout_s, max_retries=0)

    def _messages(self, prompt: Prompt) -> list[dict[str, Any]]:
        content: list[dict[str, Any]] = [{"type": "text", "text": prompt.text}]
        for _name, image in prompt.images:
            data, mime = encode_image(image, self.image_format)
            url = f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"
            content.append({"type": "image_url", "image_url": {"url": url}})
        return [{"role": "system", "content": prompt.system}, {"role": "user", "content": content}]

    def generate(self, prompt: Prompt) -> str:
        options: dict[str, Any] = {}
        if self.json_mode:
            options["response_format"] = {"type": "json_object"}
        if self.temperature is not None:
            options["temperature"] = self.temperature
        openai = self._openai
        try:
            completion = self.client.chat.completions.create(model=self.model, messages=self._messages(prompt),
                                                             **options)
        except openai.APITimeoutError as exc:
            raise ModelTransientError(f"timed out: {exc}") from exc
        except openai.APIConnectionError as exc:
            raise ModelTransientError(f"connection failed: {exc}") from exc
        except openai.APIStatusError as exc:
            message = f"HTTP {exc.status_code}: {exc.message}"
            if is_retryable_status(exc.status_code):
                raise ModelTransientError(message, retry_after_seconds(exc.response.headers)) from exc
            raise ModelRequestError(message) from exc
        except (openai.APIError, ValueError) as exc:  # a 200 whose body is not a chat completion
            raise ModelTransientError(f"unusable response: {type(exc).__name__}: {exc}") from exc
        if not completion.choices:
            return ""
        return completion.choices[0].message.content or ""

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "base_url": self.base_url or "(OPENAI_BASE_URL or api.openai.com)"}

    def close(self) -> None:
        self.client.close()
