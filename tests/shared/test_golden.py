"""Contract test: the bytes old peers send and expect. A wire change that breaks them fails here.

If a change is intended, bump the message's VERSION and regenerate with
``SKILLSHOT_REGEN_GOLDEN=1 pytest tests/shared/test_golden.py`` — then old peers get a clear
"unknown schema version" error instead of misreading fields.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from shared.messages import (
    MESSAGE_TYPES,
    ActionChunk,
    CheckpointAnnouncement,
    Command,
    EpisodeEvent,
    ErrorReply,
    Frame,
    JudgeRequest,
    JudgeVerdict,
    Observation,
    PolicyRequest,
    Reply,
    SkillDescription,
    Snapshot,
    StepRequest,
    StepResult,
    ValueRequest,
    ValueScore,
    decode,
    encode,
)

GOLDEN = Path(__file__).parent / "golden"


def _obs():
    return Observation(robot_id="r0", step=7, time=0.7, episode=2, seed=11,
                       cameras={"front": np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3)},
                       state={"proprio": np.linspace(0, 1, 9, dtype=np.float32)})


SAMPLES = {
    "observation": _obs(),
    "action_chunk": ActionChunk(actions=np.linspace(-1, 1, 16 * 7, dtype=np.float32).reshape(16, 7),
                                source="policy", checkpoint="ckpt-1"),
    "step_request": StepRequest(actions=np.ones((2, 7), np.float32), source="pick", segment=1, value=-0.3, stage=2),
    "step_result": StepResult(observation=_obs(), applied=8, done=False),
    "frame": Frame(observation=_obs(), action=np.arange(7, dtype=np.float32), source="pick", segment=0,
                   value=0.25, stage=1),
    "snapshot": Snapshot(robot_id="r0", data={"qpos": np.zeros(3), "step": 4, "rng": {"state": "123"}}),
    "policy_request": PolicyRequest(observation=_obs(), instruction="stack the cubes",
                                    noise=np.full((16, 7), 0.5, np.float32)),
    "value_request": ValueRequest(observation=_obs(), actions=np.zeros((16, 7), np.float32), instruction="stack"),
    "value_score": ValueScore(value=-0.25, predicted_state=np.ones(9, np.float32), checkpoint="v-1"),
    "skill_description": SkillDescription(name="pick_cube", description="pick up the red cube"),
    "judge_request": JudgeRequest(question="verify", robot_id="r0", instruction="stack the cubes",
                                  stages=("pick red", "place red"),
                                  skills=(SkillDescription(name="pick", description="pick a cube"),),
                                  cameras={"front": np.zeros((2, 2, 3), np.uint8)}, stage=0, skill="pick"),
    "judge_verdict": JudgeVerdict(question="select", answer=True, stage=1, skill="place", reason="r", backend="sim-truth"),
    "episode_event": EpisodeEvent(robot_id="r0", episode=2, step=40, kind="verify", data={"accepted": True, "v": 0.1}),
    "checkpoint": CheckpointAnnouncement(model="policy/stack3", checkpoint_id="c2", path="/ckpt/c2", step=300,
                                         parent="c1", metrics={"loss": 0.01}),
    "error": ErrorReply(service="policy", kind="WireError", message="bad", field="observation.step"),
    "command": Command(name="reset", args={"seed": 3}),
    "reply": Reply(data={"ok": True, "n": 3}),
}


def test_every_message_type_has_a_golden_sample():
    assert set(SAMPLES) == set(MESSAGE_TYPES)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_golden_bytes(name):
    path = GOLDEN / f"{name}.msgpack"
    data = encode(SAMPLES[name])
    if os.environ.get("SKILLSHOT_REGEN_GOLDEN") == "1":
        path.write_bytes(data)
    golden = path.read_bytes()
    assert data == golden, f"{name}: encoding changed; old peers would break (see module docstring)"
    decoded = decode(golden)
    assert encode(decoded) == golden
