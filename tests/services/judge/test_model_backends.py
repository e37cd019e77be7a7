"""The OpenAI-compatible and Gemini backends, with the real client libraries, against loopback servers."""

from __future__ import annotations

import base64
import logging
import time

import cv2
import numpy as np
import pytest
from fake_model_apis import FakeModelAPI, Recorded, Scripted, api_error
from judge_helpers import stack3_request

from services.judge.backends import ChatModel, ModelJudge, RetryPolicy
from services.judge.config import JudgeConfig
from services.judge.prompt import SYSTEM_PROMPT
from services.judge.service import build_backend

KEY = "sk-judge-test-0123456789"
SELECT_PICK_BLUE = {"needs_repair": True, "stage": 2, "skill": "pick", "reason": "the blue cube is on the table"}


@pytest.fixture(params=["openai", "gemini"])
def api(request):
    server = FakeModelAPI(request.param)
    yield server
    server.close()


def judge_for(api: FakeModelAPI, timeout_s: float = 5.0, retries: int = 2):
    base_url = api.url + "/v1" if api.api == "openai" else api.url
    config = JudgeConfig(backend=api.api, model="judge-test", base_url=base_url, api_key_env="JUDGE_TEST_KEY",
                         timeout_s=timeout_s, retries=retries, backoff_s=0.01)
    return build_backend(config, env={"JUDGE_TEST_KEY": KEY})


def sent_text_and_images(api: str, recorded: Recorded) -> tuple[str, str, list[np.ndarray]]:
    """(system text, user text, decoded RGB images) of one recorded API request."""
    body = recorded.body
    if api == "openai":
        system, user = body["messages"]
        texts = [p["text"] for p in user["content"] if p["type"] == "text"]
        urls = [p["image_url"]["url"] for p in user["content"] if p["type"] == "image_url"]
        assert all(u.startswith("data:image/png;base64,") for u in urls)
        blobs = [base64.b64decode(u.split(",", 1)[1]) for u in urls]
        system_text = system["content"]
    else:
        parts = body["contents"][0]["parts"]
        texts = [p["text"] for p in parts if "text" in p]
        inline = [p["inlineData"] for p in parts if "inlineData" in p]
        assert all((d.get("mimeType") or d.get("mime_type")) == "image/png" for d in inline)
        blobs = [base64.urlsafe_b64decode(d["data"] + "=" * (-len(d["data"]) % 4)) for d in inline]
        system_text = body["systemInstruction"]["parts"][0]["text"]
    images = [cv2.cvtColor(cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
              for b in blobs]
    assert len(texts) == 1
    return system_text, texts[0], images


def test_a_good_answer_and_what_the_server_received(api, caplog):
    caplog.set_level(logging.DEBUG)
    judge = judge_for(api)
    api.script(api.answer(SELECT_PICK_BLUE))
    request = stack3_request("select")
    verdict = judge.ask(request)
    assert (verdict.answer, verdict.stage, verdict.skill, verdict.backend) == (True, 2, "pick", api.api)
    assert not verdict.safe_default and verdict.reason == SELECT_PICK_BLUE["reason"]
    [sent] = api.requests
    system, text, images = sent_text_and_images(api.api, sent)
    assert system == SYSTEM_PROMPT
    assert request.instruction in text and "2: pick_blue, pick" in text and '"needs_repair"' in text
    assert len(images) == 2
    for image, name in zip(images, ("front", "wrist"), strict=True):
        np.testing.assert_array_equal(image, request.cameras[name])  # PNG: lossless, RGB order kept
    if api.api == "openai":
        assert sent.path == "/v1/chat/completions"
        assert sent.headers["authorization"] == f"Bearer {KEY}"
        assert sent.body["model"] == "judge-test" and sent.body["response_format"] == {"type": "json_object"}
        assert sent.body["temperature"] == 0
    else:
        assert sent.path.endswith("/models/judge-test:generateContent")
        assert sent.headers["x-goog-api-key"] == KEY
        assert sent.body["generationConfig"]["responseMimeType"] == "application/json"
    assert KEY not in str(judge.describe()) and judge.describe()["model"] == "judge-test"
    assert KEY not in caplog.text
    judge.close()


def test_verify_and_complete(api):
    judge = judge_for(api)
    api.script(api.answer({"repaired": True, "reason": "red sits on green"}),
               api.answer({"complete": False, "reason": "blue is not stacked"}))
    verify = judge.ask(stack3_request("verify", stage=1, skill="place"))
    assert (verify.question, verify.answer, verify.stage, verify.skill) == ("verify", True, 1, "place")
    complete = judge.ask(stack3_request("complete"))
    assert (complete.question, complete.answer, complete.safe_default) == ("complete", False, False)
    assert "stage 1 (place_red_on_green)" in sent_text_and_images(api.api, api.requests[0])[1]


def test_garbage_is_retried_with_a_note_then_answered_safely(api):
    judge = judge_for(api, retries=2)
    api.script(api.answer("I think the robot should pick the blue cube."),
               api.answer({"repaired": "yes", "reason": "looks fine"}),
               api.answer({"needs_repair": True, "stage": 9, "skill": "pick", "reason": "?"}))
    verdict = judge.ask(stack3_request("verify", stage=1, skill="place"))
    assert (verdict.answer, verdict.safe_default, verdict.stage, verdict.skill) == (False, True, 1, "place")
    assert len(api.requests) == 3
    assert "not JSON" in verdict.reason and "'repaired' must be bool" in verdict.reason
    second = sent_text_and_images(api.api, api.requests[1])[1]
    assert "Your previous reply was not valid: reply is not JSON" in second


def test_an_invalid_answer_then_a_valid_one(api):
    judge = judge_for(api)
    api.script(api.answer({"needs_repair": True, "stage": 2, "skill": "place", "reason": "wrong skill"}),
               api.answer(SELECT_PICK_BLUE))
    verdict = judge.ask(stack3_request("select"))
    assert (verdict.answer, verdict.stage, verdict.skill, verdict.safe_default) == (True, 2, "pick", False)
    assert "designated skill 'pick'" in sent_text_and_images(api.api, api.requests[1])[1]


def test_rate_limited_then_answered(api):
    judge = judge_for(api)
    api.script(api_error(api.api, 429, "slow down", headers={"Retry-After": "0.05"}),
               api_error(api.api, 503, "overloaded"),
               api.answer({"complete": True, "reason": "tower of three"}))
    verdict = judge.ask(stack3_request("complete"))
    assert (verdict.answer, verdict.safe_default) == (True, False)
    assert len(api.requests) == 3


def test_server_errors_exhaust_the_budget(api):
    judge = judge_for(api, retries=2)
    api.default = api_error(api.api, 500, "internal failure")
    verdict = judge.ask(stack3_request("select"))
    assert (verdict.answer, verdict.stage, verdict.safe_default) == (False, None, True)
    assert "500" in verdict.reason and len(api.requests) == 3


def test_a_refused_request_is_not_retried(api):
    judge = judge_for(api, retries=2)
    api.script(api_error(api.api, 401, "bad key"))
    verdict = judge.ask(stack3_request("complete"))
    assert verdict.safe_default and not verdict.answer and "401" in verdict.reason
    assert len(api.requests) == 1


def test_a_silent_server_times_out_into_a_safe_verdict_in_bounded_time(api):
    judge = judge_for(api, timeout_s=0.5, retries=1)
    api.default = Scripted(body={}, delay_s=10.0)
    started = time.monotonic()
    verdict = judge.ask(stack3_request("verify", stage=0, skill="pick"))
    elapsed = time.monotonic() - started
    assert verdict.safe_default and not verdict.answer
    assert len(api.requests) == 2 and elapsed < 4.0, elapsed  # 2 x 0.5 s timeouts + backoff, with slack
    assert "tim" in verdict.reason.lower()  # "timed out" / "Timeout"


def test_a_non_api_body_counts_as_a_failure(api):
    judge = judge_for(api, retries=1)
    api.script(Scripted(body="<html>proxy error</html>"), api.answer({"complete": True, "reason": "done"}))
    verdict = judge.ask(stack3_request("complete"))
    assert verdict.answer and not verdict.safe_default and len(api.requests) == 2


def test_the_gemini_backend_needs_a_key():
    config = JudgeConfig(backend="gemini", api_key_env="JUDGE_TEST_KEY")
    with pytest.raises(ValueError, match=r"\$JUDGE_TEST_KEY"):
        build_backend(config, env={})


def test_backoff_doubles_and_honours_retry_after_within_the_cap():
    policy = RetryPolicy(backoff_s=1.0, max_backoff_s=5.0)
    assert [policy.pause(i, None) for i in range(4)] == [1.0, 2.0, 4.0, 5.0]
    assert policy.pause(0, 0.25) == 0.25 and policy.pause(0, 100.0) == 5.0


class ExplodingModel(ChatModel):
    api, model = "openai", "broken"

    def generate(self, prompt):
        raise KeyError("a library bug")


def test_an_unexpected_client_error_still_gives_a_safe_verdict():
    verdict = ModelJudge(ExplodingModel(), RetryPolicy(retries=3)).ask(stack3_request("verify", stage=0, skill="pick"))
    assert verdict.safe_default and not verdict.answer and "KeyError" in verdict.reason
