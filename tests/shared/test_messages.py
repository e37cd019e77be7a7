"""Typed messages: construction and decode validate every field; errors name it."""

import numpy as np
import pytest

from shared import codec
from shared.errors import WireError
from shared.messages import (
    MESSAGE_TYPES,
    ActionChunk,
    CheckpointAnnouncement,
    Command,
    EpisodeEvent,
    JudgeRequest,
    JudgeVerdict,
    Observation,
    PolicyRequest,
    SkillDescription,
    ValueRequest,
    ValueScore,
    decode,
    encode,
)


def observation(**overrides):
    fields = dict(robot_id="r0", step=3, time=0.3,
                  cameras={"front": np.zeros((96, 96, 3), np.uint8), "wrist": np.ones((96, 96, 3), np.uint8)},
                  state={"proprio": np.arange(9, dtype=np.float32), "objects": np.zeros(21, np.float32)})
    return Observation(**{**fields, **overrides})


def wire_of(message):
    return message.to_wire()


def test_nested_round_trip_keeps_arrays():
    request = PolicyRequest(observation=observation(), instruction="stack", noise=np.ones((16, 7), np.float32))
    out = decode(encode(request), PolicyRequest)
    assert out.instruction == "stack"
    np.testing.assert_array_equal(out.observation.state["proprio"], np.arange(9, dtype=np.float32))
    np.testing.assert_array_equal(out.noise, np.ones((16, 7), np.float32))
    assert out.observation.cameras["wrist"].shape == (96, 96, 3)


def test_every_message_type_is_registered_under_its_name():
    assert all(name == cls.TYPE for name, cls in MESSAGE_TYPES.items())
    assert len(set(MESSAGE_TYPES)) == len(MESSAGE_TYPES)


def test_nan_action_refused_at_construction():
    actions = np.zeros((16, 7), np.float32)
    actions[3, 2] = np.nan
    with pytest.raises(WireError, match="actions: contains NaN"):
        ActionChunk(actions=actions, source="policy")


def test_nan_refused_on_decode_even_if_sender_skipped_validation():
    raw = wire_of(ActionChunk(actions=np.zeros((16, 7), np.float32), source="policy"))
    bad = np.zeros((16, 7), np.float32)
    bad[0, 0] = np.inf
    raw["actions"] = bad
    with pytest.raises(WireError) as err:
        decode(codec.packb(raw))
    assert err.value.field == "actions"


@pytest.mark.parametrize("mutate,field,problem", [
    (lambda w: w["observation"]["state"].update(proprio=np.zeros(9, np.float64)), "observation.state.proprio", "dtype"),
    (lambda w: w["observation"]["cameras"].update(front=np.zeros((96, 96), np.uint8)), "observation.cameras.front", "shape"),
    (lambda w: w["observation"].pop("robot_id"), "observation.robot_id", "missing"),
    (lambda w: w["observation"].update(step=-1), "observation.step", "minimum"),
    (lambda w: w.update(extra=1), "extra", "unknown field"),
    (lambda w: w.update(v=99), "v", "unknown schema version"),
    (lambda w: w["observation"].update(v=1), "observation.v", "unknown schema version"),  # an old peer
    (lambda w: w.update(instruction=5), "instruction", "expected a string"),
    (lambda w: w.update(noise=np.zeros(7, np.float32)), "noise", "shape"),
])
def test_bad_fields_raise_one_error_type_naming_the_field(mutate, field, problem):
    raw = wire_of(PolicyRequest(observation=observation(), instruction="stack"))
    mutate(raw)
    with pytest.raises(WireError, match=problem) as err:
        decode(codec.packb(raw), PolicyRequest)
    assert err.value.field == field


def test_unknown_type_and_wrong_expected_type():
    with pytest.raises(WireError, match="unknown message type"):
        decode(codec.packb({"type": "nope", "v": 1}))
    with pytest.raises(WireError, match="expected a policy_request"):
        decode(encode(Command(name="info")), PolicyRequest)
    with pytest.raises(WireError, match="not a message map"):
        decode(codec.packb([1, 2, 3]))


def test_truncated_message_raises_wire_error():
    data = encode(PolicyRequest(observation=observation(), instruction="stack"))
    with pytest.raises(WireError):
        decode(data[: len(data) // 3])


def test_choice_and_json_fields_are_checked():
    with pytest.raises(WireError, match="kind"):
        EpisodeEvent(robot_id="r0", episode=0, step=0, kind="explode")
    with pytest.raises(WireError, match="data.x"):
        EpisodeEvent(robot_id="r0", episode=0, step=0, kind="trigger", data={"x": float("nan")})
    with pytest.raises(WireError, match="question"):
        JudgeVerdict(question="why", answer=True)


def test_messages_are_frozen():
    chunk = ActionChunk(actions=np.zeros((16, 7), np.float32), source="policy")
    with pytest.raises(AttributeError):
        chunk.source = "skill"


def test_all_messages_round_trip():
    skills = (SkillDescription(name="pick", description="pick up the cube"),)
    samples = [
        observation(),
        ActionChunk(actions=np.zeros((16, 7), np.float32), source="pick", checkpoint="c1"),
        ValueRequest(observation=observation(), actions=np.zeros((16, 7), np.float32)),
        ValueScore(value=-0.2, predicted_state=np.zeros(9, np.float32), checkpoint="v1"),
        JudgeRequest(question="select", robot_id="r0", instruction="stack", stages=("pick", "place"),
                     skills=skills, cameras={"front": np.zeros((8, 8, 3), np.uint8)}),
        JudgeVerdict(question="verify", answer=False, stage=1, skill="pick", reason="cube fell"),
        EpisodeEvent(robot_id="r0", episode=2, step=40, kind="trigger", data={"value": -0.3}),
        CheckpointAnnouncement(model="policy/stack3", checkpoint_id="c2", path="/ckpt/c2", parent="c1"),
        Command(name="reset", args={"seed": 3}),
    ]
    for message in samples:
        assert type(decode(encode(message))) is type(message)


def test_decoded_message_equals_the_constructed_one_and_gets_fresh_defaults():
    # decode fills the instance without __init__: the result must be indistinguishable from construction
    sent = JudgeRequest(question="select", robot_id="r0", instruction="stack", stages=["pick", "place"],
                        skills=[SkillDescription(name="pick", description="pick up the cube")])
    got = decode(encode(sent), JudgeRequest)
    assert got == sent and got.stages == ("pick", "place") and got.cameras == {} and got.stage is None
    first, second = decode(encode(Command(name="flush"))), decode(encode(Command(name="flush")))
    assert first.args == {} and first.args is not second.args
    with pytest.raises(AttributeError):
        got.question = "verify"


def test_finite_check_accepts_large_values_and_refuses_any_non_finite():
    big = np.full((16, 7), 3e38, np.float32)  # finite, though their squares and sum overflow float32
    assert ActionChunk(actions=big, source="policy").actions is big
    for bad in (np.nan, np.inf, -np.inf):
        actions = big.copy()
        actions[15, 6] = bad
        with pytest.raises(WireError, match="actions: contains NaN or inf"):
            ActionChunk(actions=actions, source="policy")


def test_a_spec_with_its_own_to_wire_is_never_skipped_by_encoding():
    from shared.schema import Array, ListOf, MapOf, Nested, Optional, Spec, Str

    class Tagged(Spec):
        def check(self, value, path):
            return value

        def to_wire(self, value):
            return {"tagged": value}

    assert Str().wire_as_is and MapOf(Array("uint8")).wire_as_is and Optional(Str()).wire_as_is
    assert not Tagged().wire_as_is  # a subclass that forgot to say so still gets its to_wire called
    assert not ListOf(Tagged()).wire_as_is and not Optional(Tagged()).wire_as_is
    assert not Nested(Observation).wire_as_is
