"""Judge settings: defaults, validation, environment and flags, and the backend each one builds."""

from __future__ import annotations

import pytest

from services.judge.backends import ModelJudge, SimTruthJudge
from services.judge.config import JudgeConfig
from services.judge.service import build_backend
from shared.service import parse_config


def test_defaults_are_the_embedded_sim_truth_judge():
    config = JudgeConfig()
    assert config.backend == "sim-truth" and config.error_rates().verify_flip == 0.0
    backend = build_backend(config, state_of=lambda robot_id: {})
    assert isinstance(backend, SimTruthJudge) and backend.describe()["backend"] == "sim-truth"
    with pytest.raises(ValueError, match="state_of"):
        build_backend(config)


@pytest.mark.parametrize("field,value,problem", [
    ("backend", "claude", "backend"),
    ("verify_flip_rate", 1.5, "verify_flip"),
    ("select_wrong_rate", -0.1, "select_wrong"),
    ("timeout_s", 0.0, "timeout_s"),
    ("retries", -1, "retries"),
    ("image_format", "gif", "image_format"),
    ("workers", 0, "workers"),
])
def test_invalid_settings_are_refused(field, value, problem):
    with pytest.raises(ValueError, match=problem):
        JudgeConfig(**{field: value})


def test_environment_and_flags():
    env = {"SKILLSHOT_BACKEND": "gemini", "SKILLSHOT_COMPLETE_FLIP_RATE": "0.05", "SKILLSHOT_RETRIES": "4"}
    config = parse_config(JudgeConfig, ["--retries", "1", "--no-json-mode"], "skillshot judge", env=env)
    assert (config.backend, config.complete_flip_rate, config.retries, config.json_mode) == ("gemini", 0.05, 1, False)
    assert (config.model_name, config.key_env) == ("gemini-2.5-pro", "GEMINI_API_KEY")
    assert JudgeConfig(backend="openai").model_name == "gpt-4o"


def test_openai_without_a_key_still_serves_local_endpoints():
    config = JudgeConfig(backend="openai", base_url="http://127.0.0.1:9/v1", model="llava")
    backend = build_backend(config, env={})
    assert isinstance(backend, ModelJudge)
    assert backend.describe() == {"backend": "openai", "model": "llava", "base_url": "http://127.0.0.1:9/v1",
                                  "retries": 2}
    backend.close()
