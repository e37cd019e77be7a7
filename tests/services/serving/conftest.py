"""Tiny checkpoints (a few training steps on synthetic windows), built once per test session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from serving_helpers import HORIZON, SKILLS, synthetic_windows, train_tiny  # noqa: E402


@pytest.fixture(scope="session")
def checkpoints(tmp_path_factory):
    from services.learning import value_windows

    root = tmp_path_factory.mktemp("checkpoints")
    policy = train_tiny(root, "policy", synthetic_windows(64, 0))
    policy_b = train_tiny(root, "policy", synthetic_windows(64, 1))
    skills = train_tiny(root, "skill", synthetic_windows(64, 2, tasks=tuple(SKILLS.values())),
                    model_extra={"skills": SKILLS})
    base = synthetic_windows(40, 3)
    episode = {"observation.state": base.arrays["observation.state"],
               "observation.environment_state": base.arrays["observation.environment_state"],
               "action": base.arrays["action"][:, 0]}
    value = train_tiny(root, "value", value_windows(episode, "stack the cubes", [30], HORIZON))
    return {"policy": str(policy), "policy_b": str(policy_b), "skills": str(skills), "value": str(value)}


