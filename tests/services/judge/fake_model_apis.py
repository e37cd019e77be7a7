"""Real loopback HTTP servers that speak the OpenAI chat-completions and Gemini generateContent APIs.

Each reply comes from a script (status, JSON body, delay, headers) and every request is recorded,
so a test can drive the real client libraries into answers, garbage, 429s, 500s and timeouts
and then check what they sent.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass
class Scripted:
    """One reply: ``body`` a dict (sent as JSON) or a str (sent raw)."""

    status: int = 200
    body: Any = None
    delay_s: float = 0.0
    headers: dict[str, str] = field(default_factory=dict)


@dataclass
class Recorded:
    path: str
    headers: dict[str, str]
    body: dict[str, Any]


def openai_completion(content: str) -> Scripted:
    return Scripted(body={"id": "chatcmpl-1", "object": "chat.completion", "created": 0, "model": "judge-test",
                          "choices": [{"index": 0, "finish_reason": "stop",
                                       "message": {"role": "assistant", "content": content}}]})


def gemini_response(text: str) -> Scripted:
    return Scripted(body={"candidates": [{"content": {"role": "model", "parts": [{"text": text}]},
                                          "finishReason": "STOP", "index": 0}],
                          "modelVersion": "gemini-test"})


def api_error(api: str, status: int, message: str, headers: dict[str, str] | None = None) -> Scripted:
    if api == "openai":
        body = {"error": {"message": message, "type": "server_error", "param": None, "code": None}}
    else:
        body = {"error": {"code": status, "message": message, "status": "UNAVAILABLE"}}
    return Scripted(status=status, body=body, headers=headers or {})


ANSWERS = {"openai": openai_completion, "gemini": gemini_response}


class FakeModelAPI:
    """An HTTP server on 127.0.0.1 answering POSTs from :meth:`script`, then from ``default``."""

    def __init__(self, api: str):
        self.api = api
        self.requests: list[Recorded] = []
        self._script: list[Scripted] = []
        self.default = api_error(api, 500, "script exhausted")
        self._lock = threading.Lock()
        self._closing = threading.Event()
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 - http.server's naming
                raw = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                with fake._lock:
                    fake.requests.append(Recorded(self.path, {k.lower(): v for k, v in self.headers.items()},
                                                  json.loads(raw or b"{}")))
                    reply = fake._script.pop(0) if fake._script else fake.default
                if reply.delay_s and fake._closing.wait(reply.delay_s):
                    return
                data = reply.body.encode() if isinstance(reply.body, str) else json.dumps(reply.body).encode()
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for name, value in reply.headers.items():
                        self.send_header(name, value)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
                    pass

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self._thread = threading.Thread(target=self.server.serve_forever, args=(0.05,), daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def script(self, *replies: Scripted) -> None:
        with self._lock:
            self._script.extend(replies)

    def answer(self, payload: dict[str, Any] | str) -> Scripted:
        """A successful API reply whose model text is ``payload`` (a dict is sent as its JSON)."""
        return ANSWERS[self.api](payload if isinstance(payload, str) else json.dumps(payload))

    def close(self) -> None:
        self._closing.set()
        self.server.shutdown()
        self.server.server_close()
