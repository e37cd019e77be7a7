"""Judge backends behind one interface: sim-truth, OpenAI-compatible chat, Gemini."""

from services.judge.backends.base import JudgeBackend, JudgeRequestError, check_request, safe_verdict
from services.judge.backends.model import (
    ChatModel,
    ModelJudge,
    ModelRequestError,
    ModelTransientError,
    RetryPolicy,
)
from services.judge.backends.sim_truth import ErrorRates, SimStateUnavailable, SimTruthJudge, StateOf

__all__ = [
    "ChatModel", "ErrorRates", "JudgeBackend", "JudgeRequestError", "ModelJudge", "ModelRequestError",
    "ModelTransientError", "RetryPolicy", "SimStateUnavailable", "SimTruthJudge", "StateOf", "check_request",
    "safe_verdict",
]
